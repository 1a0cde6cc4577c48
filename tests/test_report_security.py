"""A results folder from someone else is data, never instructions (issue 20, defects 1, 2 and 9).

The report reads nothing outside its folder: the PDF renderer's URL fetcher serves only the
folder's own figures, names from result files never reach a path, the figure cache trusts only
what this user's tolerance signed, ``figures/`` must be a real folder, and no text makes the
layout slow. Each attack of the issue is reproduced with a spy that records every file opened
and every socket made."""

import builtins
import gzip
import io
import json
import os
import random
import shutil
import socket
import time
from pathlib import Path

import pytest

from tolerance.cli import main
from tolerance.errors import DataFileError, ReportError, ToleranceError
from tolerance.report import user_key
from tolerance.report.figure_cache import MANIFEST, FigureCache
from tolerance.report.folder_files import SAFE_NAME, figure_file
from tolerance.report.render import write_report
from tolerance.report.svg_safety import svg_problems
from tolerance.report.text_limits import CELL_LIMIT, TEXT_LIMIT, TITLE_LIMIT, clip

from .conftest import ROOT, STUDY_FILE

SENS_STUDY = ROOT / "studies" / "zhou2022-sensitivity.toml"


# --------------------------------------------------------------------------- the spy


class Spy:
    """Every path opened (``open``, ``io.open``, ``os.open``) and every socket made while active;
    a socket is refused (OSError), so that a test never reaches the network."""

    def __init__(self, monkeypatch):
        self.opened: list[str] = []
        self.sockets: list[tuple] = []
        spy = self
        real_open, real_os_open, real_socket = builtins.open, os.open, socket.socket

        def _record(file):
            if isinstance(file, (str, bytes, os.PathLike)):
                spy.opened.append(os.path.abspath(os.fsdecode(file)))

        def fake_open(file, *a, **k):
            _record(file)
            return real_open(file, *a, **k)

        def fake_os_open(path, *a, **k):
            if k.get("dir_fd") is None:
                _record(path)
            return real_os_open(path, *a, **k)

        class FakeSocket(real_socket):
            def __init__(self, *a, **k):
                spy.sockets.append(a)
                raise OSError("socket refused by the test's spy")

        monkeypatch.setattr(builtins, "open", fake_open)
        monkeypatch.setattr(io, "open", fake_open)
        monkeypatch.setattr(os, "open", fake_os_open)
        monkeypatch.setattr(socket, "socket", FakeSocket)

    def opened_under(self, *places) -> list[str]:
        roots = [os.path.realpath(p) for p in places]
        return [p for p in self.opened
                if any(os.path.realpath(p) == r or os.path.realpath(p).startswith(r + os.sep) for r in roots)]


@pytest.fixture
def fetched(monkeypatch):
    """The URLs the report's fetcher was asked for, with what it answered."""
    from tolerance.report import url_fetcher

    log = []
    real = url_fetcher.FolderFetcher.fetch

    def fetch(self, url, headers=None):
        try:
            response = real(self, url, headers)
        except BaseException:
            log.append((url, "refused"))
            raise
        log.append((url, "served"))
        return response

    monkeypatch.setattr(url_fetcher.FolderFetcher, "fetch", fetch)
    return log


@pytest.fixture
def other_user(monkeypatch, tmp_path_factory):
    """Another user's key: what this user's tolerance signed is not signed for them."""
    monkeypatch.setenv(user_key.KEY_ENV, str(tmp_path_factory.mktemp("other-user") / "figure-cache.key"))


def _secret_png(folder: Path) -> Path:
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    png = folder / "secret.png"
    Image.new("RGB", (30, 30), (200, 0, 0)).save(png)
    return png


def _pdf_images(pdf: Path) -> int:
    from pypdf import PdfReader

    return sum(len(page.images) for page in PdfReader(str(pdf)).pages)


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text and "Traceback" not in text, text
    return text


# --------------------------------------------------------------------------- folders


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sec") / "run"
    assert main(["run", str(STUDY_FILE), "-o", str(out), "--samples", "300", "--seed", "5", "--no-progress", "-q"]) == 0
    return out


@pytest.fixture(scope="module")
def morris_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("sec") / "morris"
    assert main(["sensitivity", str(SENS_STUDY), "--method", "morris", "--samples", "10", "--workers", "1", "-o",
                 str(out), "--no-report", "--no-progress", "-q"]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    """``cp -r``: the folder as a colleague would pass it on (links kept as links)."""
    shutil.copytree(src, dst, symlinks=True)
    return dst


# --------------------------------------------------------------------------- 1(a): names from JSON


def test_figure_names_from_result_files_are_safe_and_distinct():
    assert figure_file("sobol", "II-1") == "sobol_II-1.svg" and figure_file("morris", "none") == "morris_none.svg"
    hostile = ["evil#", "..%2F..%2Fsecret.png#", "../../x", "a/b", "a_b", "", "a?b", "\0", "é", "x" * 500,
               "COM1", ".", "..", "a b", "http://x/y"]
    names = [figure_file("morris", m) for m in hostile]
    assert all(SAFE_NAME.fullmatch(n) for n in names), names
    assert len(set(names)) == len(names)  # "a/b" and "a_b" no longer share a file
    assert figure_file("morris", "evil#").startswith("morris_evil_-")


def test_mode_name_with_a_fragment_or_escapes_embeds_no_outside_file(morris_dir, tmp_path, monkeypatch, fetched):
    """Issue 1(a): a mode renamed ``evil#`` with a link figures/morris_evil → a PNG elsewhere, and a
    percent-encoded ``..%2F`` name, embedded that PNG. Now the names map to safe file names and the
    fetcher serves only the folder's own regular files."""
    outside = tmp_path / "outside"
    png = _secret_png(outside)
    d = _copy(morris_dir, tmp_path / "m")
    sens = json.loads((d / "sensitivity.json").read_text())
    escape = "%2F".join([".."] * 6 + [*str(png).strip("/").split("/")]) + "#"
    sens["modes"] = {"evil#": sens["modes"]["II-2"], escape: sens["modes"]["none"]}
    (d / "sensitivity.json").write_text(json.dumps(sens))
    (d / "figures").mkdir()
    os.symlink(png, d / "figures" / "morris_evil")
    spy = Spy(monkeypatch)
    written = write_report(d)
    assert spy.opened_under(outside) == [] and spy.sockets == []
    assert _pdf_images(written["pdf"]) == 0  # the figures are vector graphics; no raster image came in
    assert fetched and all(state == "served" and url.startswith((d / "figures").resolve().as_uri() + "/")
                           for url, state in fetched), fetched
    made = {p.name for p in (d / "figures").iterdir() if not p.is_symlink()}
    assert made and all(SAFE_NAME.fullmatch(n) for n in made), made
    assert (d / "figures" / "morris_evil").is_symlink()  # left alone, and never read


# --------------------------------------------------------------------------- 1(b): the figure cache


def _forged_svg(png: Path) -> str:
    return ('<?xml version="1.0" encoding="utf-8"?>\n<svg xmlns="http://www.w3.org/2000/svg" '
            'xmlns:xlink="http://www.w3.org/1999/xlink" width="100pt" height="100pt" viewBox="0 0 100 100">'
            '<image x="0" y="0" width="10" height="10" href="http://127.0.0.1:9/leak.png"/>'
            '<image x="10" y="0" width="10" height="10" xlink:href="file:///etc/passwd"/>'
            f'<image x="20" y="0" width="10" height="10" xlink:href="{png.as_uri()}"/>'
            '<image x="30" y="0" width="10" height="10" xlink:href="../../outside/secret.png"/>'
            '<path d="M 0 0 L 100 100" style="stroke: #000000"/></svg>\n')


def _forge(folder: Path, name: str, svg: str, key: bytes) -> None:
    """Replace figure ``name`` by ``svg`` and make its manifest entry match it, signed with ``key``."""
    import hashlib

    (folder / "figures" / name).write_text(svg)
    manifest = json.loads((folder / "figures" / MANIFEST).read_text())
    entry = manifest[name]
    entry["svg"] = hashlib.sha256(svg.encode()).hexdigest()
    entry["mac"] = user_key.sign(key, name, entry["inputs"], entry["svg"])
    (folder / "figures" / MANIFEST).write_text(json.dumps(manifest))


def test_own_rerender_hits_even_after_cp_r(run_dir, tmp_path):
    first = FigureCache(run_dir / "figures")
    from tolerance.report.accuracy import make_figures
    from tolerance.results.run_folder import load_run

    make_figures(load_run(run_dir), first)
    assert sorted(first.hits) == sorted(n for n in first.entries)  # the run's own report signed them
    copy = _copy(run_dir, tmp_path / "copy")
    again = FigureCache(copy / "figures")
    make_figures(load_run(copy), again)
    assert sorted(again.hits) == sorted(first.hits)


def test_forged_figure_from_another_user_is_redrawn_and_nothing_outside_is_read(
        run_dir, tmp_path, monkeypatch, fetched, other_user):
    """Issue 1(b): an SVG with <image> of an http URL, /etc/passwd and a local PNG, its SHA-256 in
    figures/.cache.json (and, as strongly as an attacker can, signed with the attacker's own key),
    passed on with ``cp -r``: the render fetched the URL, opened /etc/passwd and embedded the PNG."""
    outside = tmp_path / "outside"
    png = _secret_png(outside)
    attacker = _copy(run_dir, tmp_path / "attacker")
    _forge(attacker, "qualified.svg", _forged_svg(png), user_key.user_key())  # the attacker's key
    victim_dir = tmp_path / "victim"
    victim_dir.mkdir()
    d = _copy(attacker, victim_dir / "run")
    monkeypatch.setenv(user_key.KEY_ENV, str(tmp_path / "victim-key" / "figure-cache.key"))  # the victim
    spy = Spy(monkeypatch)
    written = write_report(d)
    assert spy.sockets == [] and spy.opened_under(outside, "/etc/passwd") == []
    assert _pdf_images(written["pdf"]) == 0
    assert all(state == "served" for _, state in fetched), fetched
    assert svg_problems((d / "figures" / "qualified.svg").read_text()) == []  # redrawn


def test_forged_figure_signed_by_the_user_is_still_refused_by_its_content(run_dir, tmp_path, monkeypatch):
    """Even with a valid signature (say the key leaked), an SVG that refers outside itself is no cache hit."""
    from tolerance.report.accuracy import make_figures
    from tolerance.results.run_folder import load_run

    d = _copy(run_dir, tmp_path / "run")
    _forge(d, "qualified.svg", _forged_svg(_secret_png(tmp_path / "outside")), user_key.user_key())
    cache = FigureCache(d / "figures")
    figs = {n: s for n, _, _, s in make_figures(load_run(d), cache)}
    assert "qualified.svg" not in cache.hits and "hist_max.svg" in cache.hits
    assert svg_problems(figs["qualified.svg"]) == []


def test_a_figure_that_is_a_link_is_no_cache_hit(run_dir, tmp_path):
    from tolerance.report.accuracy import make_figures
    from tolerance.results.run_folder import load_run

    d = _copy(run_dir, tmp_path / "run")
    elsewhere = tmp_path / "elsewhere.svg"
    shutil.move(d / "figures" / "ecdf.svg", elsewhere)  # the very figure, hash and all, behind a link
    os.symlink(elsewhere, d / "figures" / "ecdf.svg")
    cache = FigureCache(d / "figures")
    make_figures(load_run(d), cache)
    assert "ecdf.svg" not in cache.hits and "hist_max.svg" in cache.hits


@pytest.mark.parametrize("manifest", ["{not json", "[" * 100000 + "]" * 100000, '{"a": ' * 5000 + "1" + "}" * 5000,
                                      '"a string"', '{"hist_max.svg": [1, 2]}', "\udcff", b"\xff\xfe\x00"])
def test_corrupt_or_deep_manifest_is_ignored_and_rebuilt(run_dir, tmp_path, manifest):
    d = _copy(run_dir, tmp_path / "run")
    path = d / "figures" / MANIFEST
    if isinstance(manifest, bytes):
        path.write_bytes(manifest)
    else:
        path.write_text(manifest, errors="surrogateescape")
    written = write_report(d, html=True, pdf=False)
    assert written["html"].is_file()
    rebuilt = json.loads(path.read_text())
    assert set(rebuilt) == {p.name for p in (d / "figures").glob("*.svg")}


def test_manifest_that_is_a_link_is_not_read_and_is_replaced(run_dir, tmp_path, monkeypatch):
    d = _copy(run_dir, tmp_path / "run")
    target = tmp_path / "elsewhere.json"
    shutil.move(d / "figures" / MANIFEST, target)
    os.symlink(target, d / "figures" / MANIFEST)
    before = target.read_text()
    spy = Spy(monkeypatch)
    write_report(d, html=True, pdf=False)
    assert spy.opened_under(target) == []
    assert target.read_text() == before and not (d / "figures" / MANIFEST).is_symlink()


def test_user_key_is_private_and_a_foreign_key_file_is_not_used(tmp_path, monkeypatch):
    path = tmp_path / "k" / "figure-cache.key"
    monkeypatch.setenv(user_key.KEY_ENV, str(path))
    key = user_key.user_key()
    assert key is not None and len(key) == 32 and path.stat().st_mode & 0o777 == 0o600
    assert user_key.user_key() == key  # made once
    path.chmod(0o644)  # readable by others: no longer a secret
    assert user_key.user_key() is None
    path.unlink()
    os.symlink(tmp_path / "nowhere", path)
    assert user_key.user_key() is None and not (tmp_path / "nowhere").exists()  # a link is never followed


# --------------------------------------------------------------------------- the fetcher


@pytest.mark.parametrize("src, why", [
    ("http://127.0.0.1:9/x.png", "not a file of the report"),
    ("https://example.invalid/x.svg", "not a file of the report"),
    ("ftp://example.invalid/x.png", "not a file of the report"),
    ("file:///etc/passwd", "outside the report's folder"),
    ("OUTSIDE", "outside the report's folder"),
    ("figures/../../outside/secret.png", "outside the report's folder"),
    ("figures/link.png", "symbolic link"),
    ("figures/fifo.png", "not a regular file"),
    ("figures/notes.txt", "not a kind of file"),
    ("figures/evil.svg", "the SVG refers outside itself"),
    ("figures/ok.svg#frag", "query or fragment"),
    ("data:text/html,<b>x</b>", "data: URL other than"),
    ("data:image/svg+xml;base64,PHN2Zy8+", "data: URL other than"),
])
def test_fetcher_refuses_everything_but_the_folders_own_figures(tmp_path, monkeypatch, src, why):
    from tolerance.report.url_fetcher import render_pdf

    outside = tmp_path / "outside"
    png = _secret_png(outside)
    d = tmp_path / "report"
    (d / "figures").mkdir(parents=True)
    os.symlink(png, d / "figures" / "link.png")
    os.mkfifo(d / "figures" / "fifo.png")
    (d / "figures" / "notes.txt").write_text("x")
    (d / "figures" / "evil.svg").write_text(_forged_svg(png))
    (d / "figures" / "ok.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
    src = png.as_uri() if src == "OUTSIDE" else src
    spy = Spy(monkeypatch)
    with pytest.raises(ReportError) as err:
        render_pdf(f'<p>x</p><img src="{src}">', d, "report.html", [src])
    text = _one_line(err.value)
    assert why in text and ("report.html" in text or "evil.svg" in text), text
    assert spy.sockets == [] and spy.opened_under(outside, "/etc/passwd", d / "figures" / "fifo.png") == []


def test_fetcher_serves_the_folders_own_figures(tmp_path):
    from tolerance.report.url_fetcher import render_pdf

    d = tmp_path / "report"
    (d / "figures").mkdir(parents=True)
    _secret_png(d / "figures")  # a PNG inside the folder is one of the kinds the report uses
    (d / "figures" / "ok.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10">'
                                          '<rect width="5" height="5"/></svg>')
    pdf = render_pdf('<img src="figures/ok.svg"><img src="figures/secret.png">', d, "report.html",
                     ["figures/ok.svg", "figures/secret.png"])
    assert pdf[:5] == b"%PDF-"


def test_svg_check_keeps_exactly_what_matplotlib_draws(run_dir):
    for svg in (run_dir / "figures").glob("*.svg"):
        assert svg_problems(svg.read_text()) == [], svg
    base = '<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink">{}</svg>'
    kept = ['<use xlink:href="#m1"/>', '<path clip-path="url(#p1)" style="fill: url(#h1)"/>',
            '<image xlink:href="data:image/png;base64,iVBORw0KGgo="/>',
            '<style type="text/css">*{stroke-linejoin: round; stroke-linecap: butt}</style>']
    refused = ['<image href="x.png"/>', '<use href="a.svg#m"/>', '<script>1</script>', '<foreignObject/>',
               '<rect style="fill: url(http://x/)"/>', '<style>@import url(x.css);</style>',
               '<rect style="fill: \\75rl(x)"/>', '<g xml:base="http://x/"/>', '<rect onload="f()"/>',
               '<image href="data:image/svg+xml,x"/>']
    assert all(svg_problems(base.format(k)) == [] for k in kept)
    assert all(svg_problems(base.format(r)) for r in refused)
    assert svg_problems('<!DOCTYPE svg [<!ENTITY a "b">]><svg>&a;</svg>')
    assert svg_problems('<?xml-stylesheet href="http://x/a.css"?><svg/>')


# --------------------------------------------------------------------------- 1(c): figures/ and planted links


def test_figures_as_a_link_to_a_folder_outside_is_refused_and_nothing_written_there(run_dir, tmp_path, capsys):
    """Issue 1(c): with figures/ a link, the report wrote .cache.json and 5 SVGs into its target."""
    d = _copy(run_dir, tmp_path / "run")
    shutil.rmtree(d / "figures")
    target = tmp_path / "outside"
    target.mkdir()
    os.symlink(target, d / "figures")
    with pytest.raises(ReportError, match="symbolic link") as err:
        write_report(d)
    _one_line(err.value)
    assert list(target.iterdir()) == []
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and "figures" in err and list(target.iterdir()) == []


def test_figures_as_a_file_is_one_line(run_dir, tmp_path, capsys):
    d = _copy(run_dir, tmp_path / "run")
    shutil.rmtree(d / "figures")
    (d / "figures").write_text("not a folder")
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and "not a folder" in err
    assert (d / "figures").read_text() == "not a folder"


def test_planted_links_are_replaced_never_written_through(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    outside = tmp_path / "outside"
    outside.mkdir()
    victims = {}
    for rel in ("report.pdf", "report.html", "figures/hist_max.svg", "figures/decline.svg"):
        victim = outside / rel.replace("/", "_")
        victim.write_text("precious")
        (d / rel).unlink(missing_ok=True)
        os.symlink(victim, d / rel)
        victims[rel] = victim
    write_report(d, html=True)
    for rel, victim in victims.items():
        assert victim.read_text() == "precious", rel
        assert (d / rel).is_file() and not (d / rel).is_symlink(), rel


def test_a_folder_where_the_report_writes_a_file_is_one_line(run_dir, tmp_path, capsys):
    d = _copy(run_dir, tmp_path / "run")
    (d / "report.pdf").unlink()
    (d / "report.pdf").mkdir()
    (d / "report.pdf" / "keep").write_text("x")
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and "report.pdf: cannot be written" in err
    assert (d / "report.pdf" / "keep").read_text() == "x"


# --------------------------------------------------------------------------- 2: long text


def test_clip_marks_what_it_leaves_out():
    from markupsafe import Markup

    assert clip("abc", 10) == "abc" and clip(5, 1) == 5 and clip(Markup("<b>" * 100), 10) == Markup("<b>" * 100)
    text = clip("x" * 100_000, TITLE_LIMIT)
    assert len(text) <= TITLE_LIMIT and text.endswith("[truncated: 99,860 of 100,000 characters not shown]")
    assert TITLE_LIMIT < CELL_LIMIT < TEXT_LIMIT


@pytest.mark.slow
def test_a_100000_character_title_and_a_100_kb_description_render_in_seconds(run_dir, tmp_path):
    """Issue 2: a 100,000-character title (and a 100 KB description) did not render in minutes: the layout time
    grew with the square of the text (2,000 characters 14 s, 10,000 more than 300 s). Measured on the issue's
    machine: 100,000-character title and its --set in the provenance 12 s, of which drawing the figures 5 s."""
    d = _copy(run_dir, tmp_path / "run")
    title, description = "x" * 100_000, "y" * 100_000
    res = json.loads((d / "results.json").read_text())
    res["study"].update(title=title, description=description, name="n" * 100_000)
    res["modes"]["none"]["label"] = "z" * 100_000
    (d / "results.json").write_text(json.dumps(res))
    prov = json.loads((d / "provenance.json").read_text())
    prov["command"] = ["tolerance", "run", "study.toml", "--set", f"study.title={title}"]
    (d / "provenance.json").write_text(json.dumps(prov))
    t0 = time.perf_counter()
    written = write_report(d, html=True)
    seconds = time.perf_counter() - t0
    assert seconds < 120, seconds  # generous: about 10 s here
    html = written["html"].read_text()
    assert "x" * 100 in html and "x" * (TEXT_LIMIT + 1) not in html and "characters not shown]" in html
    assert written["pdf"].stat().st_size > 10_000


def test_every_interpolated_string_is_clipped(run_dir, tmp_path):
    d = _copy(run_dir, tmp_path / "run")
    res = json.loads((d / "results.json").read_text())
    res["study"]["description"] = "w " * 50_000
    (d / "results.json").write_text(json.dumps(res))
    html = write_report(d, html=True, pdf=False)["html"].read_text()
    assert "w " * (TEXT_LIMIT // 2 + 10) not in html and "of 100,000 characters not shown]" in html


@pytest.mark.slow
def test_names_in_figures_are_plain_text_and_clipped(morris_dir, tmp_path):
    """A mode named ``a$\\frac$`` made matplotlib's mathtext fail ('unexpected' ValueError), and a
    100,000-character name took 135 s: the PDF renderer sets an SVG text in quadratic time."""
    import re

    d = _copy(morris_dir, tmp_path / "m")
    sens = json.loads((d / "sensitivity.json").read_text())
    sens["modes"] = {"a$\\frac$": sens["modes"]["II-2"], "m" * 100_000: sens["modes"]["none"]}
    sens["inputs"][0]["alias"] = "$\\undefined$" + "y" * 100_000
    (d / "sensitivity.json").write_text(json.dumps(sens))
    t0 = time.perf_counter()
    write_report(d)
    assert time.perf_counter() - t0 < 90  # about 6 s here
    svgs = [p.read_text() for p in (d / "figures").glob("*.svg")]
    assert any(">a$\\frac$: max(Δ)<" in s for s in svgs)  # drawn as written
    longest = max(len(m) for s in svgs for m in re.findall(r"<text[^>]*>(.*?)</text>", s, re.S))
    assert longest <= 120


# --------------------------------------------------------------------------- 9: report folders that are not


def _deep_json(depth: int) -> str:
    return "[" * depth + "]" * depth


@pytest.mark.parametrize("name", ["results.json", "provenance.json"])
@pytest.mark.parametrize("depth", [100_000, 70])
def test_deeply_nested_result_file_is_one_line_naming_it(run_dir, tmp_path, capsys, name, depth):
    d = _copy(run_dir, tmp_path / "run")
    (d / name).write_text('{"a": ' + _deep_json(depth) + "}")
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and err.count("\n") == 1 and name in err and "nested" in err
    assert "unexpected" not in err


def test_deeply_nested_distributions_file_is_one_line_naming_it(run_dir, tmp_path, capsys):
    from tolerance.results.distributions import read_distributions

    d = _copy(run_dir, tmp_path / "run")
    (d / "samples.parquet").unlink()  # the figures are then drawn from the distribution data
    shutil.rmtree(d / "figures")
    (d / "distributions.json.gz").write_bytes(gzip.compress(_deep_json(100_000).encode()))
    with pytest.raises(DataFileError, match="distributions.json.gz"):
        read_distributions(d / "distributions.json.gz")
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and "distributions.json.gz" in err and "unexpected" not in err


def test_a_lone_surrogate_in_a_result_file_is_one_line(morris_dir, tmp_path, capsys):
    d = _copy(morris_dir, tmp_path / "m")
    text = (d / "sensitivity.json").read_text().replace('"II-2"', '"II-\\ud800"')
    (d / "sensitivity.json").write_text(text)
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error:") and "sensitivity.json" in err and "unexpected" not in err


# --------------------------------------------------------------------------- a fuzz over report folders

_NAMES = ["evil#", "..%2F..%2Fx.png#", "../../../etc/passwd", "a/b", "é ü", "%00", "\u202e", "x" * 300,
          "file:///etc/passwd", "http://127.0.0.1:9/", "<img src=x>", "\t\n", "", "#", "?", "..", "a$\\frac$", "$x$"]


def _mutate(rng: random.Random, d: Path, outside: Path, kind: str) -> str:
    if kind == "names":
        sens = json.loads((d / "sensitivity.json").read_text())
        a, b = rng.sample(_NAMES, 2)
        sens["modes"] = dict(zip((a, b), sens["modes"].values(), strict=True))
        for i in sens["inputs"][:2]:
            i["alias"] = rng.choice(_NAMES)
        (d / "sensitivity.json").write_text(json.dumps(sens))
        return f"modes {a!r}, {b!r}"
    if kind == "nested":
        name = rng.choice(["sensitivity.json", "provenance.json"])
        (d / name).write_text('{"kind": ' + _deep_json(rng.choice([65, 3000, 200_000])) + "}")
        return f"nested {name}"
    if kind == "link":
        (d / "figures").mkdir(exist_ok=True)
        rel = rng.choice(["report.pdf", "figures/morris_none.svg", "figures/morris_II-2.svg", "figures/.cache.json"])
        os.symlink(outside / "secret.png", d / rel)
        return f"link {rel}"
    if rng.random() < 0.5:
        os.symlink(outside, d / "figures")
        return "figures -> outside"
    (d / "figures").write_text("x")
    return "figures is a file"


@pytest.mark.slow
def test_fuzz_report_folders_read_nothing_outside_and_fail_in_one_line(morris_dir, tmp_path, monkeypatch):
    rng = random.Random(20)
    outside = tmp_path / "outside"
    _secret_png(outside)
    before = sorted(p.name for p in outside.iterdir())
    for case in range(12):
        d = _copy(morris_dir, tmp_path / f"case{case}")
        what = _mutate(rng, d, outside, ("names", "nested", "names", "link", "figures", "names")[case % 6])
        with monkeypatch.context() as m:
            spy = Spy(m)
            try:
                write_report(d)
            except ToleranceError as exc:
                _one_line(exc)
            assert spy.sockets == [] and spy.opened_under(outside) == [], what
        assert sorted(p.name for p in outside.iterdir()) == before, what
        assert (outside / "secret.png").read_bytes()[:4] == b"\x89PNG", what
