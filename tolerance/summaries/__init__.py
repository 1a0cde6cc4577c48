"""Console summaries of results: their layout and one builder per result kind.

:mod:`.layout` holds :class:`Summary` and :class:`Table` (text and HTML); the other modules,
one per result kind, build a result's :class:`Summary` from its JSON-safe dict (``to_dict()``).
They depend only on the vocabulary (:mod:`tolerance.quantities`), so that a result's
``summary()``, the command line and the reports word the same numbers the same way.
"""

from .layout import Summary, Table

__all__ = ["Summary", "Table"]
