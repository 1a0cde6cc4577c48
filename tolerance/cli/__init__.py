"""Command line: ``tolerance COMMAND …`` (``tolerance --help``; docs/index.md).

One module per command (:mod:`.run`, :mod:`.sensitivity`, :mod:`.validate`, :mod:`.allocate`,
:mod:`.diff`, :mod:`.report`), each with its parser and what it does; the options they share are
parent parsers (:mod:`.options`) over the value types of :mod:`.arguments`; :mod:`.prepare` and
:mod:`.outcome` are what a command does before and after its work, :mod:`.progress` its bars,
and :mod:`.app` the entry point :func:`main`.

Exit status: 0 success; 1 an error in a study, data file or output folder (one
``error:`` line, no traceback unless ``--debug``); 2 a command-line usage error;
3 with ``--check``, a verdict that is not a pass; 130 interrupted (Ctrl-C); 143 terminated
(SIGTERM), 129 hung up (SIGHUP).
"""

from .app import main

__all__ = ["main"]
