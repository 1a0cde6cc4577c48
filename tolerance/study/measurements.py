"""CMM measurements of real dockings: reading, checking, and gaps by Eq. 18.

The file format (``docs/measurements.md``) is long form, one row per measuring
point, CSV (leading ``#`` lines are comments) or Parquet:

============================  ==========================================================
column                        meaning
============================  ==========================================================
``group``                     compensation mode of the docking (``none``, ``I``, ``II-2`` …)
``docking``                   docking id, unique within its group
``point``                     measuring-point index 1..n
``fixed_x_mm`` … ``_z_mm``    point probed on the fixed part's end face (``_um`` allowed)
``work_x_mm`` … ``_z_mm``     the same point on the workpiece's end face
``standoff_mm`` (optional)    commanded stand-off s of the measured step (default 0)
``fixed_axis_x/_y/_z`` (opt.) fixed part's axis direction n_F in CMM axes (default +z)
``fixed_pose_x_mm`` …         (opt.) the fixed part's measured pose (x, y, z in mm; alpha, beta,
``fixed_pose_gamma_deg``      gamma in degrees): checked and carried into the per-docking table
``timestamp``, ``notes``,     optional, carried through (any other column is an error,
``operator``, ``extra_*``     so that a misspelt ``standof_mm`` cannot pass unnoticed)
============================  ==========================================================

Per-docking columns must be constant within a docking. Every problem is an error
that names the file, the row (file line for CSV) and the column; nothing is dropped.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import DataFileError
from ..model.docking import gap_indexes, measured_gaps
from .schema import MAX_ANGLE_DEG, MAX_LENGTH_MM, MAX_STANDOFF_MM, fmt_number, printable

__all__ = ["Measurements", "load_measurements", "check_path", "POINT_COLUMNS"]

POINT_COLUMNS = tuple(f"{side}_{ax}" for side in ("fixed", "work") for ax in "xyz")
_LENGTH_UNITS = {"mm": 1.0, "um": 1e-3}
_AXIS = ("fixed_axis_x", "fixed_axis_y", "fixed_axis_z")
_TEXT_OPTIONAL = ("timestamp", "notes")
_MAX_LISTED = 5

#: Ranges of the numeric columns (docs/measurements.md#ranges), in mm, degree or none.
_COORD_RANGE = (-MAX_LENGTH_MM, MAX_LENGTH_MM)  # CMM coordinates and the pose's position: 100 m
_STANDOFF_RANGE = (-MAX_STANDOFF_MM, MAX_STANDOFF_MM)  # as a study's standoff_mm
_AXIS_RANGE = (-1e6, 1e6)  # a direction, normalised; any length but 0
_ANGLE_RANGE = (-MAX_ANGLE_DEG, MAX_ANGLE_DEG)
_MAX_POINTS = 10_000  # as a study's measuring_circle.points


@dataclass(frozen=True, eq=False)
class Measurements:
    """Checked measurements and their per-docking gap indexes (mm)."""

    path: str
    sha256: str
    comments: list[str]
    n_points: int
    dockings: object  #: pandas DataFrame, one row per docking (group, docking, max_gap_mm, std_gap_mm, …)
    gaps: np.ndarray  #: ``(D, n)`` gaps Δ_j (mm), rows in the order of ``dockings``

    @property
    def groups(self) -> list[str]:
        return list(dict.fromkeys(self.dockings["group"]))

    def group(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(max(Δ), σ(Δ))`` per docking of group ``name``."""
        d = self.dockings[self.dockings["group"] == name]
        return d["max_gap_mm"].to_numpy(), d["std_gap_mm"].to_numpy()


def _rows(where, idx) -> str:
    idx = list(idx)
    text = ", ".join(str(i) for i in idx[:_MAX_LISTED])
    return text + (f" and {len(idx) - _MAX_LISTED} more" if len(idx) > _MAX_LISTED else "")


#: Optional per-docking fixed-part pose (as the CMM measured it before the docking): checked, carried through.
_POSE = ("fixed_pose_x_mm", "fixed_pose_y_mm", "fixed_pose_z_mm",
         "fixed_pose_alpha_deg", "fixed_pose_beta_deg", "fixed_pose_gamma_deg")
_KNOWN = {"group", "docking", "point", "standoff_mm", "standoff_um", *_AXIS, *_POSE, *_TEXT_OPTIONAL, "operator"}


def _read(path: Path):
    """The raw table (strings for CSV), the leading comment lines, the row label
    ("line" or "row") and each data row's number (file line for CSV)."""
    import csv

    import pandas as pd

    check_path(path)
    suffix = path.suffix.lower()
    if suffix == ".parquet":
        try:
            frame = pd.read_parquet(path)
        except Exception as exc:
            raise DataFileError(f"{path}: cannot be read as Parquet ({printable(exc, 200)})") from None
        return frame, [], "row", np.arange(1, len(frame) + 1)
    if suffix not in (".csv", ".txt"):
        raise DataFileError(f"{path}: unknown measurement format {suffix!r} (use .csv or .parquet)")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Excel's "CSV UTF-8") is dropped
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{path}: not UTF-8 text ({printable(exc, 200)})") from None
    except OSError as exc:
        raise DataFileError(f"{path}: cannot be read ({printable(exc, 200)})") from None
    import io

    lines = io.StringIO(text, newline="").readlines()  # physical lines, ends kept (\n, \r\n)
    comments, skip = [], 0
    for line in lines:  # the preamble: comment lines (and blank lines among them)
        if line.startswith("#"):
            comments.append(line[1:].strip())
        elif line.strip():
            break
        skip += 1
    header, rows, numbers = None, [], []
    reader = csv.reader(io.StringIO("".join(lines[skip:]), newline=""), skipinitialspace=True)
    try:
        for fields in reader:
            lineno = skip + reader.line_num
            if not fields or all(not f.strip() for f in fields):
                continue  # blank line
            if header is None:
                header = [f.strip() for f in fields]
                header_line = lineno
                if "" in header:
                    raise DataFileError(
                        f"{path}: line {lineno}: column {header.index('') + 1} of the header has no name "
                        "(a trailing comma?)"
                    )
                dup = sorted({h for h in header if header.count(h) > 1})
                if dup:
                    raise DataFileError(f"{path}: line {lineno}: column(s) {_names(dup)} given twice in the header")
                continue
            if len(fields) != len(header):
                raise DataFileError(
                    f"{path}: line {lineno}: {len(fields)} fields, but the header (line "
                    f"{header_line}) has {len(header)} columns"
                )
            rows.append(fields)
            numbers.append(lineno)
    except csv.Error as exc:
        raise DataFileError(f"{path}: line {skip + reader.line_num}: not readable as CSV ({printable(exc, 200)})") from None
    if header is None:
        raise DataFileError(f"{path}: no header line")
    return pd.DataFrame(rows, columns=header, dtype=str), comments, "line", np.array(numbers, dtype=int)


def check_path(path) -> Path:
    """``path`` as a measurement file that exists; DataFileError naming what it is otherwise."""
    path = Path(path)
    if path.is_dir():
        raise DataFileError(f"{path}: is a directory, not a measurement file")
    if not path.exists():
        raise DataFileError(f"{path}: measurement file not found")
    if not path.is_file():
        raise DataFileError(f"{path}: is not a regular file")
    return path


def _names(names) -> str:
    """Column names (from the file) for a message, non-printable characters escaped."""
    return printable(", ".join(printable(n, 60) for n in names), 300)


def _numeric(frame, col: str, path: Path, label: str, lineno, valid=None, unit: str | None = None,
             rule: str | None = None):
    """Column as float; non-numeric, missing (empty, NaN) and out-of-range values
    (±inf, beyond ``valid`` = (lower, upper) in the column's own unit) are errors naming rows."""
    import pandas as pd

    raw = frame[col]
    text = None
    if raw.dtype == object or pd.api.types.is_string_dtype(raw):
        text = raw.astype(str).str.strip()
        values = pd.to_numeric(text, errors="coerce")
        empty = text.isin(["", "nan", "NaN", "NA", "null"])
        bad = values.isna() & ~empty
        if bad.any():
            rows = [lineno[i] for i in np.flatnonzero(bad.to_numpy())]
            example = text[bad].iloc[0]
            raise DataFileError(
                f"{path}: {label} {_rows(path, rows)}: column {printable(col)}: non-numeric value \"{printable(example)}\""
            )
    else:
        values = pd.to_numeric(raw, errors="coerce")
    values = values.to_numpy(dtype=float)
    nan = np.isnan(values)
    if nan.any():
        rows = [lineno[i] for i in np.flatnonzero(nan)]
        raise DataFileError(
            f"{path}: {label} {_rows(path, rows)}: column {printable(col)}: missing value (empty or NaN); "
            f"{int(nan.sum())} such row(s); fix or remove the docking explicitly"
        )
    lo, hi = valid if valid is not None else (-np.inf, np.inf)
    out = ~(np.isfinite(values) & (values >= lo) & (values <= hi))
    if out.any():
        rows = [lineno[i] for i in np.flatnonzero(out)]
        i = int(np.flatnonzero(out)[0])
        got = printable(text.iloc[i]) if text is not None else repr(float(values[i]))
        rule = rule or (f"must be ≥ {fmt_number(lo)} and ≤ {fmt_number(hi)}" + (f" ({unit})" if unit else "")
                        if valid is not None else "must be a finite number")
        raise DataFileError(
            f"{path}: {label} {_rows(path, rows)}: column {printable(col)}: {rule}; got {got}; "
            f"{int(out.sum())} such row(s)"
        )
    return values


def _text(col):
    """An id column as stripped text; nulls become "" (reported as empty values) and
    whole floats lose their ".0" (a Parquet writer may store ids 1, 2, … as floats)."""
    import pandas as pd

    def one(v):
        if v is None or (isinstance(v, float) and not np.isfinite(v)) or v is pd.NA:
            return ""
        if isinstance(v, float) and v.is_integer() and abs(v) < 2**53:
            return str(int(v))
        return str(v).strip()

    return pd.Series([one(v) for v in col], index=col.index, dtype=object)


def _unit_column(frame, base: str, path: Path) -> tuple[str, float]:
    found = [(f"{base}_{u}", f) for u, f in _LENGTH_UNITS.items() if f"{base}_{u}" in frame.columns]
    if not found:
        raise DataFileError(f"{path}: missing column {base}_mm (point coordinates in mm; {base}_um also accepted)")
    if len(found) > 1:
        raise DataFileError(f"{path}: column {base} given twice ({', '.join(c for c, _ in found)})")
    return found[0]


class _Sheet(NamedTuple):
    """A measurement file being read: its path, its table, and how its rows are named and numbered."""

    path: Path
    frame: object  #: pandas DataFrame
    label: str  #: "line" or "row"
    lineno: np.ndarray  #: the file's line (or row) number of each table row

    def rows(self, mask) -> str:
        return _rows(self.path, [self.lineno[i] for i in np.flatnonzero(np.asarray(mask))])

    def numeric(self, col, valid, unit=None, rule=None):
        return _numeric(self.frame, col, self.path, self.label, self.lineno, valid, unit, rule=rule)


def load_measurements(path, *, n_points: int | None = None, groups=None) -> Measurements:
    """Read and check a measurement file; compute Eq. 18 gaps and Eq. 4 indexes.

    Parameters
    ----------
    n_points : int, optional
        Points per docking the study's measuring circle has; every docking must have
        exactly these (default: the count of the first docking).
    groups : iterable of str, optional
        Allowed group names (the simulation's modes).
    """
    import pandas as pd

    path = Path(path)
    frame, comments, label, lineno = _read(path)
    if frame.empty:
        raise DataFileError(f"{path}: no data rows")
    frame.columns = [str(c).strip() for c in frame.columns]
    sheet = _Sheet(path, frame, label, lineno)
    _check_columns(sheet)
    coords = {}
    for base in POINT_COLUMNS:
        col, factor = _unit_column(frame, base, path)
        valid = tuple(b / factor for b in _COORD_RANGE)
        coords[base] = sheet.numeric(col, valid, col.rsplit("_", 1)[1]) * factor
    group, docking, point = _keys(sheet, groups)
    ids, rows_of, n = _dockings(sheet, group, point, zip(group, docking, strict=True), n_points)
    per_docking, pose_cols = _per_docking_values(sheet, ids, rows_of)

    order = np.array([sorted(rows_of[k], key=lambda i: point[i]) for k in ids])  # (D, n)
    qf = np.stack([coords["fixed_x"], coords["fixed_y"], coords["fixed_z"]], axis=-1)[order]
    qw = np.stack([coords["work_x"], coords["work_y"], coords["work_z"]], axis=-1)[order]
    first_row = order[:, 0]
    standoff = per_docking["standoff"]
    gaps = measured_gaps(qf, qw, axis=per_docking["axis"][first_row], standoff=standoff[first_row])
    mx, sd = gap_indexes(gaps)
    out = pd.DataFrame({
        "group": [k[0] for k in ids],
        "docking": [k[1] for k in ids],
        "points": n,
        "standoff_mm": standoff[first_row],
        "max_gap_mm": mx,
        "std_gap_mm": sd,
        "first_" + label: lineno[order.min(axis=1)],
    })
    for c in pose_cols:
        out[c] = per_docking[c][first_row]
    for col in [*_TEXT_OPTIONAL, "operator", *(c for c in frame.columns if c.startswith("extra_"))]:
        if col in frame.columns:
            out[col] = frame[col].astype(str).to_numpy()[first_row]
    return Measurements(
        path=str(path), sha256=hashlib.sha256(path.read_bytes()).hexdigest(), comments=comments,
        n_points=n, dockings=out, gaps=gaps,
    )


def _check_columns(sheet: _Sheet) -> None:
    """The key columns are there, once each, and every other column is known or ``extra_<name>``."""
    path, frame = sheet.path, sheet.frame
    for col in ("group", "docking", "point"):
        if col not in frame.columns:
            raise DataFileError(f"{path}: missing column {col!r} (columns: {_names(frame.columns)})")
    dup_cols = frame.columns[frame.columns.duplicated()].tolist()
    if dup_cols:
        raise DataFileError(f"{path}: duplicate column(s) {_names(dup_cols)}")
    known = _KNOWN | {f"{b}_{u}" for b in POINT_COLUMNS for u in _LENGTH_UNITS}
    unknown = [c for c in frame.columns if c not in known and not c.startswith("extra_")]
    if unknown:
        raise DataFileError(
            f"{path}: unknown column(s) {_names(unknown)} (check the spelling; extra information goes in "
            "columns named extra_<name>, which are carried through unread)"
        )


def _keys(sheet: _Sheet, groups):
    """``(group, docking, point)`` of every row: groups among ``groups``, no empty names, whole point
    numbers, no point twice in a docking."""
    import pandas as pd

    path, frame, label, lineno = sheet
    group = _text(frame["group"])
    if (group == "").any():
        raise DataFileError(f"{path}: {label} {sheet.rows(group == '')}: column group: empty value")
    if groups is not None:
        allowed = list(groups)
        bad = ~group.isin(allowed)
        if bad.any():
            raise DataFileError(
                f"{path}: {label} {sheet.rows(bad)}: column group: \"{printable(group[bad].iloc[0])}\" is not a mode "
                f"of the simulation ({', '.join(allowed)})"
            )
    docking = _text(frame["docking"])
    if (docking == "").any():
        raise DataFileError(f"{path}: {label} {sheet.rows(docking == '')}: column docking: empty value")
    rule = f"must be a whole number ≥ 1 and ≤ {_MAX_POINTS}"
    point = sheet.numeric("point", (1, _MAX_POINTS), rule=rule)
    wrong = point != np.round(point)
    if np.any(wrong):
        i = int(np.flatnonzero(wrong)[0])
        raise DataFileError(f"{path}: {label} {lineno[i]}: column point: {rule}; got {printable(frame['point'].iloc[i])}")
    point = point.astype(int)
    key = pd.DataFrame({"group": group, "docking": docking, "point": point})
    dup = key.duplicated(keep=False).to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        same = (dup & (key["group"] == key["group"].iloc[i]).to_numpy()
                & (key["docking"] == key["docking"].iloc[i]).to_numpy() & (key["point"] == key["point"].iloc[i]).to_numpy())
        raise DataFileError(
            f"{path}: {label}s {sheet.rows(same)}: duplicate point {point[i]} of docking "
            f"{docking.iloc[i]!r} in group {group.iloc[i]!r}"
        )
    return group, docking, point


def _dockings(sheet: _Sheet, group, point, keys, n_points):
    """``(ids, rows_of, n)``: the dockings in file order, the rows of each, and the points per docking;
    every docking must have exactly the points 1..n."""
    path, _, label, lineno = sheet
    rows_of: dict[tuple, list[int]] = {}
    for i, k in enumerate(keys):
        rows_of.setdefault(k, []).append(i)
    ids = list(rows_of)
    n = n_points if n_points is not None else len(rows_of[ids[0]])
    for k in ids:
        r = rows_of[k]
        pts = sorted(point[r])
        if len(r) != n or pts != list(range(1, n + 1)):
            missing = sorted(set(range(1, n + 1)) - set(pts))
            extra = sorted(set(pts) - set(range(1, n + 1)))
            detail = (f"has {len(r)} points, expected {n}" if len(r) != n else "has the wrong point indices")
            if missing:
                detail += f"; missing point(s) {', '.join(map(str, missing[:_MAX_LISTED]))}"
            if extra:
                detail += f"; point(s) out of range 1..{n}: {', '.join(map(str, extra[:_MAX_LISTED]))}"
            raise DataFileError(
                f"{path}: {label}s {lineno[r[0]]}–{lineno[r[-1]]}: docking {k[1]!r} of group {k[0]!r} {detail}"
            )
    return ids, rows_of, n


def _per_docking_values(sheet: _Sheet, ids, rows_of):
    """``({name: per-row values}, pose columns)``: the stand-off, the fixed part's axis and the pose
    columns, each the same on every point of a docking."""
    path, frame, label, lineno = sheet
    standoff = np.zeros(len(frame))
    scol = [c for c in ("standoff_mm", "standoff_um") if c in frame.columns]
    if len(scol) > 1:
        raise DataFileError(f"{path}: column standoff given twice ({', '.join(scol)})")
    if scol:
        unit = scol[0].rsplit("_", 1)[1]
        valid = tuple(b / _LENGTH_UNITS[unit] for b in _STANDOFF_RANGE)
        standoff = sheet.numeric(scol[0], valid, unit) * _LENGTH_UNITS[unit]
    axis = np.tile([0.0, 0.0, 1.0], (len(frame), 1))
    present = [c for c in _AXIS if c in frame.columns]
    if present and len(present) != 3:
        raise DataFileError(f"{path}: give all of {', '.join(_AXIS)} or none; got {', '.join(present)}")
    if present:
        axis = np.column_stack([sheet.numeric(c, _AXIS_RANGE) for c in _AXIS])
        norm = np.linalg.norm(axis, axis=1)
        if np.any(norm == 0):
            i = int(np.flatnonzero(norm == 0)[0])
            raise DataFileError(f"{path}: {label} {lineno[i]}: columns fixed_axis_x/_y/_z: zero vector")
    per_docking = {"standoff": standoff, "axis": axis}
    pose_cols = [c for c in _POSE if c in frame.columns]
    for c in pose_cols:
        valid, unit = (_ANGLE_RANGE, "deg") if c.endswith("_deg") else (_COORD_RANGE, "mm")
        per_docking[c] = sheet.numeric(c, valid, unit)
    for name, values in per_docking.items():
        for k in ids:
            r = rows_of[k]
            v = values[r]
            diff = np.any(v != v[0], axis=-1) if v.ndim > 1 else v != v[0]
            if diff.any():
                j = r[int(np.argmax(diff))]
                col = {"standoff": scol[0] if scol else "standoff", "axis": "fixed_axis_x/_y/_z"}.get(name, name)
                raise DataFileError(
                    f"{path}: {label} {lineno[j]}: column {col}: differs within docking {k[1]!r} of group {k[0]!r} "
                    "(a per-docking value must be the same on all its points)"
                )
    return per_docking, pose_cols
