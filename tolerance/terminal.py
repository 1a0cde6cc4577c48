"""Text bound for a terminal, with its control characters escaped.

Titles, names, notes and paths come from files and command lines that someone else may have
written. Printed raw, an ESC or CSI sequence in them sets the window title, clears the
screen or rewrites earlier lines; a bidirectional override reorders what the reader sees.
Everything the command line prints (:class:`tolerance.summaries.Summary`, the "results written
to" lines, the error lines) passes through :func:`escape_controls`, which writes such
characters as Python escapes (``\\x1b``, ``\\x9b``, ``\\u202e``): visible, inert, and still
telling the reader what was there.
"""

from __future__ import annotations

import unicodedata

__all__ = ["escape_controls"]

#: Bidirectional formatting characters (Unicode UAX #9): embeddings, overrides, isolates, marks.
_BIDI = (0x061C, 0x200E, 0x200F, *range(0x202A, 0x202F), *range(0x2066, 0x206A))


def _table() -> dict[int, str]:
    """C0 (with DEL) and C1 controls, line and paragraph separators, and the bidi formatting
    characters, each mapped to its Python escape."""
    codes = [c for c in range(0xA0) if unicodedata.category(chr(c)) == "Cc"] + [0x2028, 0x2029, *_BIDI]
    return {c: repr(chr(c))[1:-1] for c in codes}


_ESCAPES = _table()
_BY_KEPT: dict[str, dict[int, str]] = {}


def escape_controls(text, keep: str = "\n\t") -> str:
    """``text`` (anything, as ``str``) with every control character escaped, except those in
    ``keep``: by default the newlines and tabs of a layout; ``keep=""`` for one line (a path,
    a table cell) where a newline is no layout but an injected line."""
    table = _BY_KEPT.get(keep)
    if table is None:
        table = _BY_KEPT[keep] = {c: e for c, e in _ESCAPES.items() if chr(c) not in keep}
    return str(text).translate(table)
