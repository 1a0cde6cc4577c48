"""How much of a text a report prints: stated limits, so that no input makes its layout slow.

weasyprint's layout time grows much faster than the text wherever a long run of characters
may break anywhere: in a table cell laid out automatically it is quadratic (a 2,000-character
title in the provenance table took 14 s; 10,000 more than 300 s). The report therefore
prints every string of its context clipped (:func:`clip`, a jinja2 ``finalize``):

- :data:`TITLE_LIMIT` characters of a title or a study name (headings, running headers);
- :data:`CELL_LIMIT` of a cell of a data table, whose long unbroken runs also get
  soft breaks (:func:`soft_breaks`), since those tables are laid out automatically;
- :data:`TEXT_LIMIT` of any other text (a description, a note, a provenance value).

A clipped text ends with a visible mark, ``… [truncated: N of M characters not shown]``; the
result files keep every character. The stylesheet lets long words wrap where wrapping is
cheap (headings, paragraphs, the fixed-layout key/value tables).
"""

from __future__ import annotations

import re

__all__ = ["TITLE_LIMIT", "CELL_LIMIT", "TEXT_LIMIT", "clip", "soft_breaks", "finalize", "long_cell"]

#: Characters of a title or a name the report prints.
TITLE_LIMIT = 200
#: Characters of a cell of a data table.
CELL_LIMIT = 300
#: Characters of any other text.
TEXT_LIMIT = 5000
#: A cell longer than this may wrap (data tables keep short cells on one line).
WRAP_CELL = 40

_RUN = re.compile(r"\S{41,}")
_ZWSP = "\u200b"


def clip(text, limit: int = TEXT_LIMIT):
    """``text`` if it has at most ``limit`` characters, else its start and a mark saying how much
    was left out. Anything but a plain string (numbers, markup made by the templates) is
    returned as it is."""
    if type(text) is not str or len(text) <= limit:  # noqa: E721 - Markup (a str subclass) is the templates' own
        return text
    keep = max(limit - 60, limit // 2)
    return f"{text[:keep]}… [truncated: {len(text) - keep:,} of {len(text):,} characters not shown]"


def soft_breaks(text, every: int = 20):
    """``text`` with a zero-width space after every ``every`` characters of each run of more
    than 40 non-space characters: break opportunities for a table laid out automatically,
    which breaking anywhere (CSS ``overflow-wrap: anywhere``) would make quadratic."""
    if type(text) is not str or len(text) <= WRAP_CELL:  # noqa: E721
        return text
    return _RUN.sub(lambda m: _ZWSP.join(m.group(0)[i:i + every] for i in range(0, len(m.group(0)), every)), text)


def long_cell(text) -> bool:
    """Whether a data-table cell is long enough to wrap rather than stay on one line."""
    return type(text) is str and len(text) > WRAP_CELL  # noqa: E721


def finalize(value):
    """The jinja2 ``finalize`` of the report templates: every string printed at most :data:`TEXT_LIMIT`."""
    return clip(value, TEXT_LIMIT)
