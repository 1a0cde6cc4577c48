"""Figure plumbing shared by every report: fixed-layout matplotlib figures (no pyplot state), SVG out."""

from __future__ import annotations

import io
import re

from .text_limits import FIGURE_TEXT_LIMIT, clip_label

__all__ = ["COLORS", "mode_color", "figure", "grid", "style", "to_svg", "plain_texts", "flatten_groups"]

COLORS = ["#4d4d4d", "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"]


def mode_color(mode: str) -> str:
    """The one colour of a compensation mode in every figure of every report: grey for
    none, blue for I, then orange, green, red … for II-1, II-2, II-3 …; any other name
    gets a colour of the palette's tail from its characters (the same in every run).
    Colours mean modes only; other series are told apart by greys, hatches and markers."""
    if mode == "none":
        return COLORS[0]
    if mode == "I":
        return COLORS[1]
    m = re.fullmatch(r"II-(\d+)", mode)
    if m:
        return COLORS[2 + (max(1, int(m.group(1))) - 1) % (len(COLORS) - 2)]
    return COLORS[5 + sum(map(ord, mode)) % (len(COLORS) - 5)]


def figure(width_mm: float, height_mm: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width_mm / 25.4, height_mm / 25.4))


def grid(fig, nrow: int = 1, ncol: int = 1, *, left=14.0, right=4.0, bottom=11.0, top=7.0, wgap=16.0, hgap=15.0):
    """Axes on a fixed grid with margins and gaps in mm (a fixed layout: fast and the
    same in every report, unlike a layout engine run at each draw)."""
    w, h = (v * 25.4 for v in fig.get_size_inches())
    axes = fig.subplots(nrow, ncol, squeeze=False)
    fig.subplots_adjust(
        left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
        wspace=wgap / ((w - left - right - (ncol - 1) * wgap) / ncol) if ncol > 1 else 0.0,
        hspace=hgap / ((h - top - bottom - (nrow - 1) * hgap) / nrow) if nrow > 1 else 0.0,
    )
    return axes


def style(ax, numeric_x: bool = True, numeric_y: bool = True):
    from matplotlib.ticker import MaxNLocator

    if numeric_x:  # fewer ticks: legible at print size, and faster to draw
        ax.xaxis.set_major_locator(MaxNLocator(7))
    if numeric_y:
        ax.yaxis.set_major_locator(MaxNLocator(6))
    ax.grid(True, color="0.88", linewidth=0.5)
    ax.set_axisbelow(True)
    ax.tick_params(labelsize=7)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)


def to_svg(fig) -> str:
    """SVG text of a figure (vector graphics; text stays text, in DejaVu Sans, so the
    PDF renderer sets it with the report's own font and the SVG stays small). Its texts
    are plain (:func:`plain_texts`): a name from a result file is drawn as it is, never
    read as mathtext, and at most :data:`~tolerance.report.text_limits.FIGURE_TEXT_LIMIT`
    characters long."""
    from matplotlib import rcParams

    buf = io.StringIO()
    with _rc({"svg.fonttype": "none", "svg.hashsalt": "tolerance"}, rcParams):
        plain_texts(fig)
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return flatten_groups(buf.getvalue())


def plain_texts(fig) -> None:
    """Every text of ``fig`` that came from a name drawn as it is: never read as mathtext (a
    mode named ``a$\\frac$`` would not parse), and clipped to
    :data:`~tolerance.report.text_limits.FIGURE_TEXT_LIMIT` characters with a mark (the PDF
    renderer sets an SVG's text in time quadratic in its length). Tick labels given as text
    (names) get the same through their formatter; matplotlib's own number labels (a log axis
    writes ``$10^{3}$``) are left as they are. The figures' own texts are far shorter and have
    no ``$``: they are drawn unchanged."""
    from matplotlib.text import Text
    from matplotlib.ticker import FixedFormatter, FuncFormatter

    ticks = set()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            ticks.update(id(t) for tick in (*axis.majorTicks, *axis.minorTicks) for t in (tick.label1, tick.label2))
            fmt = axis.get_major_formatter()
            if isinstance(fmt, (FixedFormatter, FuncFormatter)):  # labels given as text: names
                axis.set_major_formatter(FuncFormatter(
                    lambda x, pos, fmt=fmt: clip_label(str(fmt(x, pos))).replace("$", r"\$")))
    for t in fig.findobj(Text):
        if id(t) in ticks:
            continue
        text = t.get_text()
        if "$" in text:
            t.set_parse_math(False)
        if len(text) > FIGURE_TEXT_LIMIT:
            t.set_text(clip_label(text))


_GROUP = re.compile(r'<g\b[^>]*/>|<g id="([^"]*)">|<g\b[^>]*>|</g>')
_REFERENCE = re.compile(r'(?:href="|url\()#([^")]+)')


def flatten_groups(svg: str) -> str:
    """Drop the wrappers ``<g id="...">`` that matplotlib puts around every artist.

    Such a group has no attribute but its id, so removing it (and its closing tag)
    changes nothing drawn; groups with a style, transform or clip path and any id a
    ``href``/``url(#…)`` points at are kept. The PDF renderer walks every SVG node in
    Python, so a third of the nodes is a third less of its drawing time
    (docs/reports.md, "Speed").
    """
    referenced = set(_REFERENCE.findall(svg))
    out, keep, pos = [], [], 0
    for m in _GROUP.finditer(svg):
        out.append(svg[pos:m.start()])
        pos = m.end()
        tag = m.group(0)
        if tag.endswith("/>"):  # an empty group (e.g. an axes switched off): no content, nothing to pair
            out.append(tag)
        elif tag == "</g>":
            if keep.pop():
                out.append(tag)
        elif m.group(1) is not None and m.group(1) not in referenced:
            keep.append(False)
        else:
            keep.append(True)
            out.append(tag)
    out.append(svg[pos:])
    return "".join(out)


class _rc:
    def __init__(self, values, params):
        self.values, self.params, self.saved = values, params, {}

    def __enter__(self):
        self.saved = {k: self.params[k] for k in self.values}
        self.params.update(self.values)

    def __exit__(self, *exc):
        self.params.update(self.saved)
