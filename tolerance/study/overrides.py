"""Command-line overrides of study and rig values: ``--set KEY=VALUE`` (docs/study-files.md#set).

A key is the dotted path of a value in the study file (``study.samples``,
``compensation.kappa``, ``scenario.fixed_part_scatter.sigma_tilt_deg``) or, after
``rig.``, in the rig file the study names (``rig.drive_model.precision_sigmas``). An
item of an array of tables is addressed by its index (``rig.links[0].a_mm``,
``sensitivity.inputs[2].tolerance_um``) or, in the rig, by its ``joint`` or ``name``
(``rig.links.Z.static_errors.da_mm``, ``rig.drives.alpha.precision_arcsec``). The value is
read as a TOML value (``0.01``, ``true``, ``"text"``, ``[1, 2]``, ``{ da_mm = 0.01 }``), or
as a bare string if it is not one (``--set study.title=My run``).

Overrides are applied to the parsed TOML document before it is validated, so the
schema checks them exactly as it checks a file; an error on an overridden value names
the override as its caller wrote it (:func:`attribute`): ``--set KEY=VALUE`` on the command
line, ``overrides item "KEY=VALUE"`` from Python. This module also flattens a document into the
same dotted keys (:func:`flatten`), so that a list of changes can be pasted back as
``--set`` options, and names the rig parameters a key sets (:func:`rig_parameters`), so that a
sensitivity study refuses an override of a value its design draws (:func:`refuse_drawn_overrides`).
"""

from __future__ import annotations

import copy
import re
import tomllib
from dataclasses import dataclass

from ..errors import StudyFileError, ToleranceError
from .schema import HUGE_NUMBER_TEXT, huge_integer, printable

__all__ = ["Override", "parse_override", "parse_overrides", "apply_overrides", "attribute", "flatten",
           "label_of", "attribute_to_overrides", "rig_parameters", "refuse_drawn_overrides", "RIG_PREFIX", "SET_OPTION"]

#: Keys under this prefix address the rig file the study names.
RIG_PREFIX = "rig"
#: Keys of a table that name it in an array of tables (the rig's links and drives).
_ID_KEYS = ("joint", "name")
_SEGMENT = re.compile(r"^([A-Za-z0-9_-]+)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class Override:
    """One ``--set KEY=VALUE``: the text as given, the file it addresses and the path in it."""

    text: str  #: ``compensation.kappa=0.8``, as given
    file: str  #: ``"study"`` or ``"rig"``
    path: tuple  #: path in that file's document: names (str) and indexes (int); names of items unresolved
    value: object  #: the parsed TOML value
    #: how errors name it: ``--set compensation.kappa=0.8`` or ``overrides item "compensation.kappa=0.8"``
    #: (:func:`label_of`; as from Python if not given)
    label: str = ""

    def __post_init__(self):
        if not self.label:
            object.__setattr__(self, "label", label_of(self.text))

    @property
    def key(self) -> str:
        return self.text.split("=", 1)[0].strip()

    @property
    def field(self) -> str:
        """The key as a field path of its file (``links.Z.a_mm``, ``sensitivity.inputs[0].k``)."""
        return _show_path(self.path)


#: The command line's name of an override (``parse_override(text, option=SET_OPTION)``).
SET_OPTION = "--set"


def label_of(text: str, option: str | None = None) -> str:
    """How an error names the override ``text``: after its command-line ``option``
    (``--set compensation.kappa=0.8``), or, given from Python (``option`` None), as an item of
    the ``overrides`` argument."""
    return f"{option} {printable(text, 120)}" if option else f'overrides item "{printable(text, 120)}"'


def _error(label: str, message: str) -> StudyFileError:
    return StudyFileError(label, None, message)


def _parse_value(text: str):
    """A TOML value, else the text itself (a bare string)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except (tomllib.TOMLDecodeError, ValueError):
        return text


def parse_override(text, option: str | None = None) -> Override:
    """``KEY=VALUE`` → :class:`Override`; a malformed key is a one-line StudyFileError naming it
    (:func:`label_of` with ``option``). An :class:`Override` is returned as it is."""
    if isinstance(text, Override):
        return text
    if not isinstance(text, str):
        raise _error(f"overrides item {text!r}"[:140], f"must be a string KEY=VALUE; got a {type(text).__name__}")
    label = label_of(text, option)
    if "=" not in text:
        raise _error(label, "must be KEY=VALUE, e.g. compensation.kappa=0.8 (docs/study-files.md#set)")
    key, raw = (part.strip() for part in text.split("=", 1))
    if not key:
        raise _error(label, "the key before '=' is empty; give a dotted key, e.g. study.samples=20000")
    path: list = []
    for seg in key.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            raise _error(label, f'key segment "{printable(seg)}" must be a name of letters, digits, _ or -, '
                               "optionally followed by [index] (e.g. rig.links[0].a_mm)")
        path.append(m.group(1))
        path += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    file = "study"
    if path[0] == RIG_PREFIX:
        file, path = "rig", path[1:]
        if not path or not isinstance(path[0], str):
            raise _error(label, "give a key of the rig file after rig., e.g. rig.links.Z.static_errors.da_mm=0.02 "
                               "(to change which rig the study uses, set study.rig)")
    huge = huge_integer(f"v = {raw}") if re.fullmatch(r"[+-]?[0-9_]+", raw) else None
    if huge is not None:  # tomllib cannot read it, and it is no bare string either
        raise _error(label, f"a whole number of {huge[2]:,} digits; {HUGE_NUMBER_TEXT}")
    return Override(text=text, file=file, path=tuple(path), value=_parse_value(raw), label=label)


def parse_overrides(texts, option: str | None = None) -> tuple[Override, ...]:
    """Every item of ``texts`` (``KEY=VALUE`` strings or :class:`Override`) as an Override; a
    single string is refused (a Python caller meant a list of one)."""
    if isinstance(texts, str):
        raise _error(label_of(texts, option), 'overrides is a list of "KEY=VALUE" strings; got one string '
                                               '(write overrides=["KEY=VALUE"])')
    return tuple(parse_override(t, option) for t in (texts or ()))


def _item(node: list, part, label: str, where: str) -> int:
    """Index of the item ``part`` (an index, or a joint/name) of array ``node``."""
    if isinstance(part, int):
        if part >= len(node):
            raise _error(label, f"{where} has {len(node)} item{'s' if len(node) != 1 else ''} "
                               f"(indexes 0..{len(node) - 1}); got [{part}]")
        return part
    for key in _ID_KEYS:
        hits = [i for i, x in enumerate(node) if isinstance(x, dict) and x.get(key) == part]
        if len(hits) == 1:
            return hits[0]
    names = [str(next((x[k] for k in _ID_KEYS if k in x), f"[{i}]")) for i, x in enumerate(node) if isinstance(x, dict)]
    known = f" (items: {printable(', '.join(names), 200)})" if names else ""
    raise _error(label, f'{where} has no item with joint or name "{printable(part)}"{known}; '
                       f"address an item by its index, e.g. {where}[0]")


def _show_path(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else ("." if out else "") + str(p)
    return out


def apply_overrides(doc: dict, overrides, prefix: str = "") -> tuple[dict, dict]:
    """A deep copy of ``doc`` with every override set; returns (document, {override label: field path}).

    The field path is the override's path as the schema's errors name it (items by
    index, ``links[0].a_mm``), for :func:`attribute`. Intermediate tables that are absent
    are created (the schema then checks that they may be there); a key that cannot be
    reached (an index past the end, a value that is not a table) is an error here.
    """
    doc = copy.deepcopy(doc)
    fields: dict[str, str] = {}
    for ov in overrides:
        node, resolved = doc, []
        for depth, part in enumerate(ov.path):
            last = depth == len(ov.path) - 1
            where = (prefix + _show_path(resolved)) or "the file"
            if isinstance(node, list):
                i = _item(node, part, ov.label, where)
                resolved.append(i)
                if last:
                    node[i] = copy.deepcopy(ov.value)
                else:
                    node = node[i]
                continue
            if not isinstance(node, dict):
                raise _error(ov.label, f"{where} is a value, not a table; it has no key {printable(part)}")
            if isinstance(part, int):
                raise _error(ov.label, f"{where} is a table, not an array; it has no item [{part}]")
            resolved.append(part)
            if last:
                node[part] = copy.deepcopy(ov.value)
            else:
                if part not in node:
                    nxt = ov.path[depth + 1]
                    if isinstance(nxt, int):
                        raise _error(ov.label, f"{prefix + _show_path(resolved)} is not in the file; set the whole "
                                              "array instead")
                    node[part] = {}
                node = node[part]
        fields[ov.label] = prefix + _show_path(resolved)
    return doc, fields


def attribute(exc: StudyFileError, fields: dict, prefix: str = "", others=(), note: bool = True) -> StudyFileError:
    """``exc`` (an error in a document changed by overrides) as an error of the override (by its
    label, :func:`label_of`) whose value it is about, if it is about one: the field is the override's key, lies inside
    it, or holds it (``sensitivity.inputs[0]`` for ``sensitivity.inputs[0].tolerance_um``).
    ``prefix`` is put before the error's field (``"rig."`` for an error of the rig file). An
    error about another value says (if ``note``) that the file was changed by these overrides
    (and ``others``, the labels of overrides of another file that may have caused it)."""
    field = prefix + exc.field if exc.field else ""
    for label, path in reversed(list(fields.items())):  # the last override of a key wins, as it was applied last
        inside = field == path or field.startswith((path + ".", path + "["))
        holds = bool(field) and path.startswith((field + ".", field + "["))
        if inside or holds:
            return StudyFileError(label, field or None, exc.reason)
    if not note or (not fields and not others):
        return exc
    given = printable(" ".join([*fields, *others]), 200)
    return StudyFileError(exc.path, exc.field, f"{exc.reason} (with {given})")


def attribute_to_overrides(exc: StudyFileError, texts, labels) -> StudyFileError:
    """``exc``, an error of a loaded study's value found after loading (e.g. by the adaptive rule), as
    :func:`attribute` names it: by the study override (``texts``, named by ``labels``: a study's
    ``overrides`` and ``override_labels``) that set the value, or noting the overrides it was found with."""
    fields = {}
    for text, label in zip(texts, labels, strict=False):
        ov = parse_override(text)
        if ov.file == "study":
            fields[label] = ov.field
    return attribute(exc, fields)


def _label(items: list, i: int):
    """How :func:`flatten` names item ``i`` of an array of tables: its joint or name if every
    item has a distinct one (and it is a plain name), else ``[i]``."""
    for key in _ID_KEYS:
        ids = [x.get(key) if isinstance(x, dict) else None for x in items]
        if all(isinstance(v, str) and _SEGMENT.match(v) and "[" not in v for v in ids) and len(set(ids)) == len(ids):
            return ids[i]
    return i


def flatten(doc: dict, prefix: str = "") -> dict:
    """``{dotted key: value}`` of every value of a TOML document, in the key syntax of ``--set``.

    Arrays of tables are entered (items by joint or name, else by index); arrays of values
    are values. ``prefix`` is put before every key (``"rig."``).
    """
    out: dict = {}

    def walk(node, key: str) -> None:
        if isinstance(node, dict):
            if not node and key:
                out[key] = {}
            for k, v in node.items():
                walk(v, f"{key}.{k}" if key else str(k))
        elif isinstance(node, list) and node and all(isinstance(x, dict) for x in node):
            for i, item in enumerate(node):
                label = _label(node, i)
                walk(item, f"{key}.{label}" if isinstance(label, str) else f"{key}[{label}]")
        else:
            out[key] = node

    walk(doc, "")
    return {prefix + k: v for k, v in out.items()}


#: A rig override of a link's static error (``links.Z.static_errors.da_mm``, ``links[0].static_errors.da_mm``)
#: and of a drive's precision (``drives.alpha.precision_arcsec``), by the field path of :attr:`Override.field`.
_STATIC_ERROR = re.compile(r"links(?:\.(\w+)|\[(\d+)\])\.static_errors\.(\w+?)_[a-z]+")
_DRIVE_PRECISION = re.compile(r"drives\.(\w+)\.precision_[a-z]+")


def rig_parameters(override: Override) -> set[str]:
    """The rig parameters an override of the rig sets, as a sensitivity design names its inputs:
    ``{"Z.da"}`` for ``rig.links.Z.static_errors.da_mm``, ``{"link1.da"}`` for ``rig.links[0]…``,
    ``{"alpha"}`` for a drive's precision; empty for any other key."""
    if override.file != RIG_PREFIX:
        return set()
    m = _STATIC_ERROR.fullmatch(override.field)
    if m:
        joint, index, param = m.groups()
        return {f"{joint}.{param}"} if joint is not None else {f"link{int(index) + 1}.{param}"}
    d = _DRIVE_PRECISION.fullmatch(override.field)
    return {d.group(1)} if d else set()


def refuse_drawn_overrides(texts, drawn: set[str]) -> None:
    """A ``--set rig.…`` of a value that a sensitivity design draws (one of the ``drawn`` input
    names: a listed static error, a listed drive's precision) would change nothing: refused,
    rather than recorded as a change that did not act."""
    for o in parse_overrides(texts):
        hit = rig_parameters(o) & drawn
        if hit:
            raise ToleranceError(f"--set {o.text}: {next(iter(hit))} is an input of the sensitivity design, "
                                 "drawn from its [[sensitivity.inputs]] tolerance, so the rig's value is not used; "
                                 "change its tolerance with --set sensitivity.inputs[…].tolerance_… instead")
