"""A printable summary of a result: titled text tables that render as text and HTML.

Every result's ``summary()`` returns a :class:`Summary` (as statsmodels' results
do): ``print(result.summary())`` shows plain text, ``summary.as_html()`` gives an
HTML fragment, and notebooks show it through ``_repr_html_``. A summary holds
strings only: the result formats its own numbers; this module only lays them out.

Its text is bound for a terminal, and its strings may come from files someone else wrote
(a study title, a mode or an input name, a cost note): the text escapes their control
characters (:func:`tolerance.terminal.escape_controls`). A table cell is one line, so a
newline or tab in it is escaped too; a paragraph keeps its newlines and tabs.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field

from ..terminal import escape_controls

__all__ = ["Summary", "Table"]


@dataclass(frozen=True)
class Table:
    """One table: a header row, body rows of cells (strings) and per-column alignment.

    ``align`` holds ``"<"`` (left) or ``">"`` (right) per column; by default the first
    column is left-aligned and the others right-aligned.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    title: str = ""
    align: tuple[str, ...] | None = None

    def __post_init__(self):
        object.__setattr__(self, "header", tuple(self.header))
        object.__setattr__(self, "rows", tuple(tuple(r) for r in self.rows))
        n = len(self.header)
        for r in self.rows:
            if len(r) != n:
                raise ValueError(f"table row has {len(r)} cells, the header {n}: {r!r}")
        if self.align is None:
            object.__setattr__(self, "align", ("<",) + (">",) * (n - 1))

    def as_text(self) -> str:
        header = [escape_controls(h, keep="") for h in self.header]
        rows = [[escape_controls(c, keep="") for c in r] for r in self.rows]
        widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]

        def line(cells):
            return "  ".join(f"{c:{a}{w}}" for c, a, w in zip(cells, self.align, widths, strict=True)).rstrip()

        out = [escape_controls(self.title)] if self.title else []
        out += [line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)]
        return "\n".join(out)

    def as_html(self) -> str:
        esc = html.escape
        style = {"<": "left", ">": "right"}
        head = "".join(f'<th style="text-align:{style[a]}">{esc(h)}</th>' for h, a in zip(self.header, self.align, strict=True))
        body = "".join(
            "<tr>" + "".join(f'<td style="text-align:{style[a]}">{esc(c)}</td>'
                             for c, a in zip(r, self.align, strict=True)) + "</tr>"
            for r in self.rows
        )
        cap = f"<caption>{esc(self.title)}</caption>" if self.title else ""
        return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


@dataclass(frozen=True)
class Summary:
    """Title, lines of context, tables, and closing lines (notes, warnings, verdicts).

    ``blocks`` is the body in order: each a :class:`Table` or a string (a paragraph;
    ``""`` is a blank line).
    """

    title: str
    blocks: tuple = field(default_factory=tuple)

    def __post_init__(self):
        object.__setattr__(self, "blocks", tuple(self.blocks))

    def __str__(self) -> str:
        return "\n".join([escape_controls(self.title),
                          *(b.as_text() if isinstance(b, Table) else escape_controls(b) for b in self.blocks)])

    def __repr__(self) -> str:
        return str(self)

    @property
    def tables(self) -> tuple[Table, ...]:
        return tuple(b for b in self.blocks if isinstance(b, Table))

    def as_text(self) -> str:
        return str(self)

    def as_html(self) -> str:
        parts = [f"<h4>{html.escape(self.title)}</h4>"]
        for b in self.blocks:
            if isinstance(b, Table):
                parts.append(b.as_html())
            elif b:
                parts.append(f"<p>{html.escape(b)}</p>")
        return "<div class=\"tolerance-summary\">" + "".join(parts) + "</div>"

    def _repr_html_(self) -> str:
        return self.as_html()
