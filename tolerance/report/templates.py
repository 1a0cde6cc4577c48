"""The report templates (``report_templates/``): where they are and how they render.

Templates hold layout only and are rendered with :class:`jinja2.StrictUndefined`, so
a value a template asks for and the context lacks is a
:class:`~tolerance.errors.ReportError`, never a blank. Every string they print is clipped
to a stated length (:mod:`tolerance.report.text_limits`): the ``finalize`` of the
environment, and the filters ``title_text`` and ``cell_text`` for titles and table cells.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ..errors import ReportError
from .text_limits import CELL_LIMIT, TITLE_LIMIT, clip, finalize, long_cell, soft_breaks

__all__ = ["template_dir", "environment", "render_template", "TEMPLATE"]

#: The accuracy report's template (its presence marks a template folder).
TEMPLATE = "accuracy.html.j2"


def template_dir() -> Path:
    """Folder of the report templates.

    ``$TOLERANCE_TEMPLATES`` if set; else ``report_templates/`` of the source tree
    (editable installs, a checkout) or of ``<prefix>/share/tolerance`` (wheels).
    """
    env = os.environ.get("TOLERANCE_TEMPLATES")
    if env:
        if not (Path(env) / TEMPLATE).is_file():
            raise ReportError(f"$TOLERANCE_TEMPLATES = {env}: no {TEMPLATE} there")
        return Path(env)
    candidates = [
        Path(__file__).resolve().parents[2] / "report_templates",
        Path(sys.prefix) / "share" / "tolerance" / "report_templates",
    ]
    for c in candidates:
        if (c / TEMPLATE).is_file():
            return c
    raise ReportError(f"report templates not found (looked in {', '.join(map(str, candidates))})")


def environment(folder: Path | None = None):
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(folder or template_dir())),
        undefined=jinja2.StrictUndefined,
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
        finalize=finalize,
    )
    env.filters["title_text"] = lambda text: clip(text, TITLE_LIMIT)
    env.filters["cell_text"] = lambda text: soft_breaks(clip(text, CELL_LIMIT))
    env.filters["soft_breaks"] = soft_breaks
    env.tests["long_cell"] = long_cell
    return env


def render_template(name: str, context: dict, folder: Path | None = None) -> str:
    """Render template ``name`` with ``context``; a missing value raises :class:`ReportError`."""
    import jinja2

    try:
        return environment(folder).get_template(name).render(**context)
    except jinja2.UndefinedError as exc:
        raise ReportError(f"report template {name}: {exc.message} (the report context lacks this value)") from None
    except jinja2.TemplateNotFound as exc:
        raise ReportError(f"report template not found: {exc.name}") from None
    except jinja2.TemplateSyntaxError as exc:
        raise ReportError(f"report template {exc.filename or name}, line {exc.lineno}: {exc.message}") from None
