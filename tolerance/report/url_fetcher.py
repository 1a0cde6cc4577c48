"""The PDF renderer's only way to read: the figures of the folder being rendered, nothing else.

weasyprint fetches every resource an HTML or SVG names through a URL fetcher, and its
default one opens ``file://`` anywhere and ``http(s)://``. A results folder may come from
someone else, so :func:`render_pdf` gives it :class:`FolderFetcher`, which serves exactly:

- regular files under the folder (its real path), reached without a symbolic link anywhere
  below it, whose suffix is one the report uses (``.svg``, ``.png``, fonts), and which an
  SVG refers to nothing outside itself (:func:`~tolerance.report.svg_safety.svg_problems`);
- ``data:image/png;base64,…``, the one ``data:`` URL a matplotlib SVG may hold.

Everything else (``file://`` elsewhere, ``http(s)://``, ``ftp:``, other ``data:``, a query or
fragment, ``..``) is refused. The templates only ever name ``figures/<safe name>``, which the
report has just written, so a legitimate report never meets a refusal: one fails the
render, in one line naming the URL and what asked for it (:class:`~tolerance.errors.ReportError`).
"""

from __future__ import annotations

import base64
import binascii
import os
from pathlib import Path
from urllib.parse import unquote, urljoin, urlsplit

from weasyprint import HTML
from weasyprint.urls import FatalURLFetchingError, URLFetcher, URLFetcherResponse

from ..errors import ReportError
from .folder_files import read_regular
from .svg_safety import DATA_PNG, svg_problems

__all__ = ["FolderFetcher", "render_pdf", "MEDIA_TYPES"]

#: What the report may read from its folder, by suffix.
MEDIA_TYPES = {".svg": "image/svg+xml", ".png": "image/png", ".ttf": "font/ttf", ".otf": "font/otf",
               ".woff": "font/woff", ".woff2": "font/woff2"}
_MAX_BYTES = 64 << 20


class Refused(FatalURLFetchingError):
    """A URL the fetcher does not serve (a BaseException, so that weasyprint stops)."""


class FolderFetcher(URLFetcher):
    """A weasyprint URL fetcher that serves the report's own files of ``folder`` only.

    ``html_urls`` are the URLs the report's HTML names (its figures); a refused URL among
    them was asked for by ``html_name``, any other by one of the figures. :attr:`refused`
    lists ``(asked by, what was refused)`` of every refusal, :attr:`served` the URLs served.
    """

    def __init__(self, folder: Path, html_name: str, html_urls: set[str] = frozenset()):
        super().__init__(allowed_protocols=("file", "data"), allow_redirects=False)
        self.root = os.path.realpath(folder)
        self.html_name = html_name
        self.html_urls = set(html_urls)
        self.refused: list[tuple[str, str]] = []
        self.served: list[str] = []

    def _refuse(self, url: str, why: str) -> Refused:
        who = self.html_name if url in self.html_urls else "a figure of the report"
        self.refused.append((who, f"refers to {url}, which the report does not read: {why}"))
        return Refused(f"{url}: {why}")

    def _path(self, url: str) -> str:
        """The file a ``file:`` URL names, if the report may read it; else :class:`Refused`."""
        parts = urlsplit(url)
        if parts.netloc not in ("", "localhost") or parts.query or parts.fragment or "?" in url or "#" in url:
            raise self._refuse(url, "a file URL with a host, query or fragment")
        path = unquote(parts.path, errors="strict")
        if "\0" in path or os.path.normpath(path) != path or not os.path.isabs(path):
            raise self._refuse(url, "not a plain absolute path")
        if not path.startswith(self.root.rstrip(os.sep) + os.sep):
            raise self._refuse(url, f"outside the report's folder {self.root}")
        if os.path.realpath(path) != path:
            raise self._refuse(url, "reached through a symbolic link")
        if Path(path).suffix.lower() not in MEDIA_TYPES:
            raise self._refuse(url, f"not a kind of file the report uses ({', '.join(MEDIA_TYPES)})")
        return path

    def _file(self, url: str) -> URLFetcherResponse:
        path = self._path(url)
        data = read_regular(Path(path), _MAX_BYTES)
        if data is None:
            raise self._refuse(url, f"not a regular file of at most {_MAX_BYTES >> 20} MB")
        suffix = Path(path).suffix.lower()
        if suffix == ".svg":
            try:
                problems = svg_problems(data.decode("utf-8"), most=1)
            except UnicodeDecodeError:
                problems = ["text that is not UTF-8"]
            if problems:
                self.refused.append((path, f"the SVG refers outside itself ({problems[0]}), which the report "
                                           "does not read"))
                raise Refused(f"{url}: the SVG refers outside itself")
        return URLFetcherResponse(url, data, {"Content-Type": MEDIA_TYPES[suffix]})

    def _data(self, url: str) -> URLFetcherResponse:
        if not url.startswith(DATA_PNG):
            raise self._refuse(url[:80], "a data: URL other than data:image/png;base64")
        try:
            data = base64.b64decode(url[len(DATA_PNG):], validate=True)
        except (binascii.Error, ValueError):
            raise self._refuse(url[:80], "a data: URL that is not base64") from None
        return URLFetcherResponse(url[:80], data, {"Content-Type": "image/png"})

    def fetch(self, url, headers=None):
        scheme = url.split(":", 1)[0].lower() if ":" in url else ""
        try:
            if scheme == "file":
                response = self._file(url)
            elif scheme == "data":
                response = self._data(url)
            else:
                raise self._refuse(url, "not a file of the report's folder (only its own figures are read)")
        except Refused:
            raise
        except Exception as exc:  # a URL the checks cannot even read (bad escapes, …): refused as well
            raise self._refuse(url[:200], f"unreadable URL ({type(exc).__name__})") from None
        self.served.append(url)
        return response


def render_pdf(html: str, folder: Path, html_name: str, figure_names=()) -> bytes:
    """PDF bytes of ``html`` whose relative URLs resolve in ``folder``; every resource is read
    through a :class:`FolderFetcher`. A refused URL is a :class:`ReportError` naming it and what
    asked for it (nothing is returned, so nothing is written)."""
    root = Path(os.path.realpath(folder))
    base = root.as_uri() + "/"
    fetcher = FolderFetcher(root, html_name, {urljoin(base, n) for n in figure_names})
    try:
        data = HTML(string=html, base_url=base, url_fetcher=fetcher).write_pdf()
    except Refused:
        data = None
    if fetcher.refused:
        who, what = fetcher.refused[0]
        more = f" (and {len(fetcher.refused) - 1} more)" if len(fetcher.refused) > 1 else ""
        raise ReportError(f"{who}: {what}{more}; the PDF is not written: the report reads only the SVG and PNG "
                          "figures inside its own folder")
    return data
