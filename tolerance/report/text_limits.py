"""How much of a text a report prints: stated limits, so that no input makes its layout slow.

weasyprint's layout time grows much faster than the text wherever a long run of characters
may break anywhere: in a table cell laid out automatically it is quadratic (a 2,000-character
title in the provenance table took 14 s; 10,000 more than 300 s). The report therefore
prints every string of its context clipped (:func:`clip`, a jinja2 ``finalize``):

- :data:`TITLE_LIMIT` characters of a title or a study name (headings, running headers);
- :data:`CELL_LIMIT` of a cell of a data table, whose long unbroken runs also get
  soft breaks (:func:`soft_breaks`), since those tables are laid out automatically;
- :data:`TEXT_LIMIT` of any other text (a description, a note, a provenance value), whose runs
  of more than :data:`LONG_RUN` characters without a space get soft breaks;
- :data:`FIGURE_TEXT_LIMIT` of a text drawn in a figure (:func:`clip_label`; weasyprint sets
  the text of an SVG in time quadratic in its length as well).

A clipped text ends with a visible mark, ``… [truncated: N of M characters not shown]``; the
result files keep every character. The stylesheet lets long words wrap where wrapping is
cheap (headings, paragraphs, the fixed-layout key/value tables).
"""

from __future__ import annotations

import re

__all__ = ["TITLE_LIMIT", "CELL_LIMIT", "TEXT_LIMIT", "FIGURE_TEXT_LIMIT", "clip", "clip_label", "soft_breaks",
           "finalize", "long_cell"]

#: Characters of a title or a name the report prints.
TITLE_LIMIT = 200
#: Characters of a cell of a data table.
CELL_LIMIT = 300
#: Characters of any other text.
TEXT_LIMIT = 5000
#: Characters of a text drawn in a figure (a title, a tick label, a point's label).
FIGURE_TEXT_LIMIT = 120
#: A cell longer than this may wrap (data tables keep short cells on one line).
WRAP_CELL = 40

_ZWSP = "\u200b"
#: A run of characters with no break opportunity (the zero-width space is one).
_RUN = re.compile(r"[^\s\u200b]+")
#: A run longer than this in any text gets soft breaks too (no legitimate one is: a SHA-256 has 64).
LONG_RUN = 200


def clip(text, limit: int = TEXT_LIMIT):
    """``text`` if it has at most ``limit`` characters, else its start and a mark saying how much
    was left out. Anything but a plain string (numbers, markup made by the templates) is
    returned as it is."""
    if type(text) is not str or len(text) <= limit:  # noqa: E721 - Markup (a str subclass) is the templates' own
        return text
    keep = max(limit - 60, limit // 2)
    return f"{text[:keep]}… [truncated: {len(text) - keep:,} of {len(text):,} characters not shown]"


def clip_label(text: str, limit: int = FIGURE_TEXT_LIMIT) -> str:
    """A text drawn in a figure, at most ``limit`` characters: its start and ``…`` if longer
    (the report's tables print the name at greater length)."""
    return text if len(text) <= limit else text[:limit - 1] + "…"


def soft_breaks(text, every: int = 20, longer_than: int = WRAP_CELL):
    """``text`` with a zero-width space after every ``every`` characters of each run of more
    than ``longer_than`` characters without a break opportunity: where a table laid out
    automatically may break it, and a paragraph breaks it fast (breaking anywhere, CSS
    ``overflow-wrap: anywhere``, is quadratic in the run in a table and slow elsewhere)."""
    if type(text) is not str or len(text) <= longer_than:  # noqa: E721
        return text

    def split(m):
        run = m.group(0)
        return run if len(run) <= longer_than else _ZWSP.join(run[i:i + every] for i in range(0, len(run), every))

    return _RUN.sub(split, text)


def long_cell(text) -> bool:
    """Whether a data-table cell is long enough to wrap rather than stay on one line."""
    return type(text) is str and len(text) > WRAP_CELL  # noqa: E721


def finalize(value):
    """The jinja2 ``finalize`` of the report templates: every string printed at most :data:`TEXT_LIMIT`
    characters, with soft breaks in a run of more than :data:`LONG_RUN`."""
    return soft_breaks(clip(value, TEXT_LIMIT), longer_than=LONG_RUN)
