"""What an SVG figure of a report may refer to: only itself.

A matplotlib SVG refers to nothing outside its own text: markers are ``<use xlink:href="#m…">``,
clip paths and hatches ``url(#…)``, its one stylesheet is the inline ``*{stroke-linejoin: …}``
and a raster part (none of the report's figures has one) would be an
``<image xlink:href="data:image/png;base64,…">``. An SVG read back from a results folder
(a figure-cache hit) or served to the PDF renderer is checked by :func:`svg_problems`
against exactly that: any other reference (a file, a URL, a stylesheet, a script, a foreign
object, an entity or a processing instruction) makes it a figure the report does not use
(the cache redraws it; the renderer refuses it). The check streams the text through expat
(no tree, no recursion, no DTD or entity is loaded).
"""

from __future__ import annotations

import re
from xml.parsers import expat

__all__ = ["svg_problems", "DATA_PNG"]

#: The one kind of ``data:`` URL an SVG figure may hold (a raster part, in an ``<image>``).
DATA_PNG = "data:image/png;base64,"

#: Elements that load, run or embed something (SVG 1.1 and 2, and HTML inside ``foreignObject``).
_FORBIDDEN = frozenset({
    "script", "foreignobject", "iframe", "object", "embed", "audio", "video", "canvas", "feimage", "link",
    "handler", "listener", "animation", "set", "animate", "animatemotion", "animatetransform", "discard",
    "font-face-uri", "color-profile", "cursor", "import",
})
_XML_NS = "http://www.w3.org/XML/1998/namespace"
_URL_START = re.compile(r"url\s*\(", re.IGNORECASE)
_URL = re.compile(r"url\s*\(\s*(['\"]?)(.*?)\1\s*\)", re.IGNORECASE | re.DOTALL)
#: CSS functions that load a resource besides url(): image(), image-set(), src(), cross-fade(), element().
_LOADING_FUNCTION = re.compile(r"(?<![\w-])(?:image|image-set|-webkit-image-set|src|cross-fade|element)\s*\(",
                               re.IGNORECASE)


def _css_problem(text: str) -> str | None:
    """Why a style or presentation value may load something, or None: a url() other than
    url(#id), a loading function, an at-rule (@import, @font-face) or a CSS escape (which
    could spell any of them)."""
    if "\\" in text:
        return "a CSS escape"
    if "@" in text:
        return "a CSS at-rule"
    if _LOADING_FUNCTION.search(text):
        return "a CSS function that loads a resource"
    for start in _URL_START.finditer(text):
        m = _URL.match(text, start.start())
        if m is None:
            return "a malformed url()"
        if not m.group(2).strip().startswith("#"):
            return f"url({m.group(2).strip()[:80]})"
    return None


def _local(name: str) -> tuple[str, str]:
    """``(namespace, local name)`` of an expat name given as ``"uri local"``."""
    uri, _, local = name.rpartition(" ")
    return uri, local


class _Stop(Exception):
    """Raised by a handler to end the parse at the first declaration."""


class _Check:
    def __init__(self):
        self.problems: list[str] = []
        self.in_style = 0
        self.style_text: list[str] = []

    def start(self, name, attrs):
        _, tag = _local(name)
        low = tag.lower()
        if low in _FORBIDDEN:
            self.problems.append(f"a <{tag}> element")
        if low == "style":
            self.in_style += 1
        for key, value in attrs.items():
            uri, attr = _local(key)
            if uri == _XML_NS and attr == "base":
                self.problems.append("an xml:base attribute")
            elif attr.lower() == "href":
                ok = value.startswith("#") or (low == "image" and value.startswith(DATA_PNG))
                if not ok:
                    self.problems.append(f"<{tag} href={value[:80]!r}>")
            elif attr.lower().startswith("on"):
                self.problems.append(f"an event attribute {attr}")
            elif ("(" in value or "@" in value or "\\" in value) and (why := _css_problem(value)) is not None:
                self.problems.append(f"{why} in the {attr} attribute of <{tag}>")

    def end(self, name):
        if _local(name)[1].lower() == "style":
            self.in_style -= 1
            if (why := _css_problem("".join(self.style_text))) is not None:
                self.problems.append(f"{why} in a <style> element")
            self.style_text = []

    def text(self, data):
        if self.in_style:
            self.style_text.append(data)


def svg_problems(text: str, most: int = 3) -> list[str]:
    """What in an SVG text refers outside it (at most ``most`` items); ``[]`` for a figure as
    matplotlib draws it. Text that is not well-formed XML is one problem."""
    check = _Check()
    p = expat.ParserCreate(namespace_separator=" ")
    p.StartElementHandler = check.start
    p.EndElementHandler = check.end
    p.CharacterDataHandler = check.text

    def refuse(what):
        def handler(*args):  # a declaration: stop before expat expands anything
            check.problems.append(what)
            raise _Stop

        return handler

    def doctype(name, sysid, pubid, has_internal_subset):
        if has_internal_subset:
            refuse("a DOCTYPE with an internal subset")()

    p.StartDoctypeDeclHandler = doctype
    p.EntityDeclHandler = refuse("an entity declaration")
    p.ProcessingInstructionHandler = refuse("a processing instruction")
    p.ExternalEntityRefHandler = refuse("an external entity")
    p.NotationDeclHandler = refuse("a notation declaration")
    try:
        p.Parse(text, True)
    except _Stop:
        pass
    except expat.ExpatError as exc:
        check.problems.append(f"not well-formed XML ({exc})")
    except RecursionError:  # pragma: no cover - expat does not recurse; a guard all the same
        check.problems.append("nested too deeply")
    return check.problems[:most]
