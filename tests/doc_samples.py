"""The console samples of README.md and docs/*.md, found, run and compared (tests/test_docs.py).

Every fenced block of those files says what it is in its info string:

- ``console``: commands of the tool and what they print. A line ``$ tolerance …`` is a command
  (continued over lines that end in ``\\``); the lines after it, up to the next ``$``, are its
  output: its standard output if it exits with 0, else its standard error. A line ``...`` stands for
  any number of lines (an excerpt). The commands of one file run in order, in one sandbox folder
  that holds the repository's ``studies/``, ``data/`` and ``report_templates/``, so that a later command reads the folders
  an earlier one wrote. ``NAME=value`` before ``tolerance`` sets an environment variable for it; a
  command other than ``tolerance`` (``mkdir``, ``cp``, ``python3 -c …``, to set up what a later one
  reads) runs in bash.
- ``output`` right after a ``python`` block: what that code prints, run in the same sandbox.
- anything else (``sh``, ``text``, ``toml``, ``json``, ``python`` …): not run.

The only text the comparison ignores is how long things took, which no two runs share: the wall
time of a run (a sample writes ``wall time … s``) and the stage times of a sensitivity run
(``time: sampling … s, model … s, analysis … s``). Everything else, seeds, sizes and numbers included, must be the tool's output.

``python -m tests.doc_samples --update [FILE …]`` writes the current output into the samples (not
into excerpts with ``...``, which it reports); read the diff before committing it.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The files whose samples are checked.
FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: What the sandbox holds: links to these folders of the repository.
SANDBOX_LINKS = ("studies", "data", "report_templates")
#: Terminal width of the commands (argparse wraps --help to it).
COLUMNS = "80"
ELLIPSIS = "..."
_FENCE = re.compile(r"^(\s*)(```+)\s*([\w-]*)")
_VOLATILE = [(re.compile(r"wall time \d+(?:\.\d+)? s"), "wall time … s"),
             # the stage times of a sensitivity run: "time: sampling 1.41 s, model 0.06 s, analysis 3.77 s"
             (re.compile(r"^(time: .*?)\b\d+(?:\.\d+)? s\b"), r"\1… s")]


@dataclass
class Block:
    """A fenced block: its file, first line (1-based, the opening fence), info string and lines."""

    path: Path
    line: int
    info: str
    lines: list[str]
    indent: str = ""

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


@dataclass
class Command:
    """One ``$`` command of a console block and the output the block shows for it."""

    text: str
    #: the lines that write it in the block, "$ " and continuation lines included
    source: list[str] = field(default_factory=list)
    expected: list[str] = field(default_factory=list)


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a markdown file."""
    out: list[Block] = []
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        indent, fence, info = m.groups()
        body, j = [], i + 1
        while j < len(lines) and not (lines[j].strip().startswith(fence) and lines[j].strip().strip("`") == ""):
            body.append(lines[j][len(indent):] if lines[j].startswith(indent) else lines[j].lstrip())
            j += 1
        out.append(Block(path, i + 1, info, body, indent))
        i = j + 1
    return out


def commands(block: Block) -> list[Command]:
    """The commands of a console block with the output shown for each."""
    out: list[Command] = []
    lines = list(block.lines)
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("$ "):
            text, first = line[2:], i
            while text.endswith("\\") and i + 1 < len(lines):
                i += 1
                text = text[:-1].rstrip() + " " + lines[i].strip()
            out.append(Command(text, source=lines[first:i + 1]))
        elif out:
            out[-1].expected.append(line)
        else:
            raise ValueError(f"{block.where}: a console block starts with a $ command; got {line!r}")
        i += 1
    for c in out:
        while c.expected and not c.expected[-1].strip():
            c.expected.pop()
    return out


def python_outputs(path: Path) -> list[tuple[Block, Block]]:
    """(python block, output block) pairs: an ``output`` block right after a ``python`` one."""
    bs = blocks(path)
    pairs = []
    for k, b in enumerate(bs):
        if b.info == "output":
            if k == 0 or bs[k - 1].info != "python":
                raise ValueError(f"{b.where}: an output block follows the python block it is the output of")
            pairs.append((bs[k - 1], b))
    return pairs


def normalised(lines) -> list[str]:
    """The lines without trailing spaces and trailing blank lines, and with the wall time as
    ``wall time … s`` (which is how a sample writes it)."""
    out = []
    for line in lines:
        line = line.rstrip()
        for pattern, repl in _VOLATILE:
            while pattern.search(line) and pattern.sub(repl, line, count=1) != line:
                line = pattern.sub(repl, line, count=1)
        out.append(line)
    while out and not out[-1]:
        out.pop()
    return out


def matches(expected: list[str], actual: list[str]) -> bool:
    """``actual`` is ``expected``, where a line ``...`` of ``expected`` stands for any lines."""
    exp, act = normalised(expected), normalised(actual)
    parts = ["(?:[^\n]*\n)*?" if line == ELLIPSIS else re.escape(line) + "\n" for line in exp]
    return re.fullmatch("".join(parts), "".join(f"{line}\n" for line in act)) is not None


def sandbox() -> Path:
    """A new folder holding links to the repository's studies/ and data/."""
    box = Path(tempfile.mkdtemp(prefix="tolerance-docs-"))
    for name in SANDBOX_LINKS:
        (box / name).symlink_to(ROOT / name, target_is_directory=True)
    return box


@contextlib.contextmanager
def _in(folder: Path, env: dict | None = None):
    """In ``folder``, with the sample terminal width and ``env`` set; all restored afterwards."""
    env = {"COLUMNS": COLUMNS, **(env or {})}
    old_cwd, old_env = Path.cwd(), {k: os.environ.get(k) for k in env}
    os.chdir(folder)
    os.environ.update(env)
    try:
        yield
    finally:
        os.chdir(old_cwd)
        for k, v in old_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_command(text: str, folder: Path) -> tuple[int, list[str]]:
    """Run one ``tolerance …`` command in ``folder``, in this process: (exit status, the lines it
    printed: standard output if it exits with 0, else standard error)."""
    from tolerance.cli import main

    argv = shlex.split(text, comments=True)
    env = {}
    while argv and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", argv[0]):  # NAME=value before the command
        name, value = argv.pop(0).split("=", 1)
        env[name] = value
    if argv[:1] != ["tolerance"]:
        return _shell(text, folder)
    out, err = io.StringIO(), io.StringIO()
    with _in(folder, env), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv[1:])
        except SystemExit as exc:  # --help, --version and usage errors
            code = exc.code if isinstance(exc.code, int) else 1
    text_out = out.getvalue() if code == 0 else err.getvalue()
    return code, text_out.splitlines()


def _shell(text: str, folder: Path) -> tuple[int, list[str]]:
    """A command that is not tolerance (``mkdir``, ``cp``, ``python3 -c …``, which set up what a
    later sample reads), run by bash in ``folder``."""
    import subprocess

    done = subprocess.run(["bash", "-c", text], cwd=folder, capture_output=True, text=True,
                          env={**os.environ, "COLUMNS": COLUMNS}, check=False)
    return done.returncode, (done.stdout if done.returncode == 0 else done.stderr).splitlines()


def run_python(code: str, folder: Path) -> list[str]:
    """What ``code`` prints, run in ``folder`` in a fresh namespace."""
    out = io.StringIO()
    with _in(folder), contextlib.redirect_stdout(out):
        exec(compile(code, "<doc sample>", "exec"), {"__name__": "__doc_sample__"})  # noqa: S102
    return out.getvalue().splitlines()


#: What the commands printed, by the commands of a file up to and including it: the same sequence
#: in another file prints the same (the commands are deterministic), so the last command of a file is
#: taken from here when another file ran the same sequence (README.md and docs/index.md run one study).
_PRINTED: dict[tuple, tuple[int, list[str]]] = {}


def check_file(path: Path, folder: Path | None = None) -> list[str]:
    """Run every sample of ``path``; the differences, one message each (empty: all agree)."""
    folder = folder or sandbox()
    problems = []
    cmds = [(block, cmd) for block in blocks(path) if block.info == "console" for cmd in commands(block)]
    for i, (block, cmd) in enumerate(cmds):
        key = tuple(c.text for _, c in cmds[:i + 1])
        if i == len(cmds) - 1 and key in _PRINTED:  # nothing after it reads what it wrote
            code, got = _PRINTED[key]
        else:
            code, got = _PRINTED[key] = run_command(cmd.text, folder)
        if not matches(cmd.expected, got):
            problems.append(_diff(block.where, f"$ {cmd.text} (exit {code})", cmd.expected, got))
    for py, shown in python_outputs(path):
        got = run_python("\n".join(py.lines), folder)
        if not matches(shown.lines, got):
            problems.append(_diff(shown.where, "the python block above it", shown.lines, got))
    return problems


def _diff(where: str, what: str, expected, got) -> str:
    import difflib

    lines = difflib.unified_diff(normalised(expected), normalised(got), "documented", "printed", lineterm="")
    return f"{where}: {what} prints other text than the sample:\n" + "\n".join(lines)


def update(path: Path) -> list[str]:
    """Write the current output into the samples of ``path``; returns what it could not update."""
    folder = sandbox()
    text = path.read_text(encoding="utf-8").splitlines()
    edits: list[tuple[int, int, list[str]]] = []  # (first line index, end index, new lines)
    left = []
    for block in blocks(path):
        if block.info != "console":
            continue
        new: list[str] = []
        excerpt = False
        for cmd in commands(block):
            code, got = run_command(cmd.text, folder)
            if ELLIPSIS in cmd.expected:
                excerpt = True
                if not matches(cmd.expected, got):
                    left.append(f"{block.where}: the excerpt of $ {cmd.text} no longer matches")
            new += cmd.source
            new += normalised(got)
        if not excerpt:
            edits.append((block.line, block.line + len(block.lines), [block.indent + s if s else s for s in new]))
    for py, shown in python_outputs(path):
        got = run_python("\n".join(py.lines), folder)
        edits.append((shown.line, shown.line + len(shown.lines), [shown.indent + s if s else s for s in normalised(got)]))
    for start, end, new in sorted(edits, reverse=True):
        text[start:end] = new
    path.write_text("\n".join(text) + "\n", encoding="utf-8")
    return left


if __name__ == "__main__":  # python -m tests.doc_samples --update [FILE …]
    args = sys.argv[1:]
    if not args or args[0] != "--update":
        sys.exit("usage: python -m tests.doc_samples --update [FILE …]")
    os.environ.setdefault("TOLERANCE_AOT", "0")
    for p in [Path(a).resolve() for a in args[1:]] or FILES:
        for msg in update(p):
            print(msg)
