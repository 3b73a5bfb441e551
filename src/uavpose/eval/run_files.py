"""What a run directory holds, and readers for it (the report's input; docs/design.md section 10).

The pipeline writes these files (all optional except the estimate; a missing file only makes its
report section say "not available"):

``trajectory.tum``
    The estimate, TUM ``t x y z qx qy qz qw`` (body in W).
``groundtruth.tum``
    Ground truth, same format.
``states.csv``
    One row per output state, header row with the names of :data:`STATE_COLUMNS` (any order,
    extra columns ignored unless named ``flag_*``):
    ``t`` [s]; ``p_x p_y p_z`` [m] (``p_WB``); ``v_x v_y v_z`` [m/s]; ``q_w q_x q_y q_z``
    (Hamilton ``q_WB``); ``ba_x ba_y ba_z`` [m/s²]; ``bg_x bg_y bg_z`` [rad/s]; ``scale``
    [m per VO unit], NaN before it is accepted; one-sigma columns ``sigma_p_x..z`` [m],
    ``sigma_th_x..z`` [rad] (local attitude error δθ, ``R = R̂ Exp(δθ)``), ``sigma_v_x..z`` [m/s],
    ``sigma_ba_x..z`` [m/s²], ``sigma_bg_x..z`` [rad/s], ``sigma_scale``; ``phase`` (text:
    ``wait``, ``align``, ``scale``, ``fuse``); health flags ``flag_<name>`` 0/1 per row, e.g.
    ``flag_imu_gap`` (docs/design.md 4), ``flag_cov_repaired``.
``innovations.csv``
    ``t, type, nis, dof, accepted`` (accepted 1/0): one row per update attempt (eskf.Innovation).
``scale.csv``
    ``t, estimate, sigma, n_pairs``: the WLS scale λ̂ and its standard error σ_λ (docs/design.md 6).
``scale_pairs.csv``
    ``z_vo, h_range, weight, used`` (used 1/0): the height-change pairs [VO units, m].
``time_offset.csv``
    ``t, estimate, sigma``: the camera-IMU time offset t_d and its one-sigma [s] after each
    accepted VO pose (docs/design.md 3.9).
``streams.csv`` or ``summary.json``
    Per-stream counts: csv ``stream, used, gated, late``; or json ``{"streams": {name: {"used":
    n, "gated": n, "late": n}}, ...}`` (other keys are shown as they are).
``metrics.json``
    ``{"table2": {label: blocks}}`` (or ``{"table2": blocks}``), blocks as ``table2_blocks``.
``config.yaml``
    The resolved config, shown verbatim.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

_XYZ = ("x", "y", "z")
STATE_COLUMNS: tuple[str, ...] = (
    ("t",)
    + tuple(f"p_{a}" for a in _XYZ)
    + tuple(f"v_{a}" for a in _XYZ)
    + ("q_w", "q_x", "q_y", "q_z")
    + tuple(f"ba_{a}" for a in _XYZ)
    + tuple(f"bg_{a}" for a in _XYZ)
    + ("scale",)
    + tuple(f"sigma_{b}_{a}" for b in ("p", "th", "v", "ba", "bg") for a in _XYZ)
    + ("sigma_scale", "phase")
)
"""Column names of ``states.csv`` (plus any ``flag_*`` health columns)."""
HEALTH_FLAG_PREFIX = "flag_"
INNOVATION_COLUMNS = ("t", "type", "nis", "dof", "accepted")
SCALE_COLUMNS = ("t", "estimate", "sigma", "n_pairs")
SCALE_PAIR_COLUMNS = ("z_vo", "h_range", "weight", "used")
TIME_OFFSET_COLUMNS = ("t", "estimate", "sigma")
STREAM_COLUMNS = ("stream", "used", "gated", "late")


def _parse_column(values: list[str] | tuple[str, ...]) -> np.ndarray:
    try:  # numpy parses with Python's float(); an empty field or text falls through to the loop
        return np.array(values, dtype=float)
    except ValueError:
        pass
    try:
        return np.array([float(v) if v.strip() != "" else np.nan for v in values])
    except ValueError:
        return np.array([v.strip() for v in values])


def _arrow_floats(column: Any) -> np.ndarray:
    """A pyarrow integer or floating column as float64 (empty fields, nulls here, as NaN)."""
    import pyarrow as pa

    values = column.cast(pa.float64())  # safe: raises ArrowInvalid rather than round an integer
    if values.null_count:
        values = values.fill_null(float("nan"))
    return np.frombuffer(values.buffers()[1], dtype=np.float64, count=len(values), offset=8 * values.offset).copy()


def _columns_at_once(data: list[str], header: list[str]) -> dict[str, np.ndarray] | None:
    """The columns as :func:`read_csv_columns` parses them, by pyarrow's CSV reader (about 4x numpy's
    loadtxt on a long states.csv); None where that could differ (quotes, a ragged row, a repeated
    name, a column pyarrow reads as neither numbers nor text): then the rows are read by the csv
    module. A text column goes through the same parse as there (:func:`_parse_column`)."""
    if not data or len(set(header)) != len(header) or any('"' in ln for ln in data):
        return None
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    try:
        table = pa_csv.read_csv(
            io.BytesIO("\n".join(data).encode("utf-8")),
            read_options=pa_csv.ReadOptions(column_names=header, use_threads=False),
            convert_options=pa_csv.ConvertOptions(null_values=[""], strings_can_be_null=False))
        out = {}
        for name in header:
            column = table.column(name).combine_chunks()
            if pa.types.is_integer(column.type) or pa.types.is_floating(column.type):
                out[name] = _arrow_floats(column)
            elif pa.types.is_string(column.type):
                out[name] = _parse_column(column.to_pylist())
            else:
                return None
    except pa.ArrowInvalid:
        return None
    return out


def read_csv_columns(path: Path, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Columns of a headed CSV as arrays: float where every value parses (empty = NaN), else text.

    The first line is the header (a leading ``#`` is allowed); later ``#`` lines are comments.
    """
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e})") from e
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not a text file (byte {e.start} is not UTF-8)") from None
    lines = [ln for ln in lines if ln.strip()]
    if not lines:
        raise InputError(f"{path}: empty file, expected a header row")
    header = [h.strip() for h in next(csv.reader([lines[0].lstrip("#")]))]
    data = [ln for ln in lines[1:] if not ln.startswith("#")]
    fast = _columns_at_once(data, header)
    if fast is not None:
        missing = [c for c in required if c not in header]
        if missing:
            raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
        return fast
    body = list(csv.reader(data))
    for k, r in enumerate(body, start=2):
        if len(r) != len(header):
            raise InputError(f"{path}: row {k} has {len(r)} fields, header has {len(header)}")
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)}")
    columns = list(zip(*body)) if body else [() for _ in header]
    return {name: _parse_column(col) for name, col in zip(header, columns)}


def read_json(path: Path) -> Any:
    """A JSON file's content."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read JSON ({e})") from e


def _count(value: Any, where: str) -> int:
    """A per-stream count: a non-negative whole number, else an error naming ``where``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {value!r} is not a count") from None
    if not (np.isfinite(number) and number >= 0 and number == int(number)):
        raise InputError(f"{where}: {value!r} is not a count (a whole number >= 0)")
    return int(number)


def stream_counts(run_dir: Path) -> dict[str, dict[str, int]] | None:
    """Per-stream used/gated/late counts from ``streams.csv`` or ``summary.json``, or None."""
    path = run_dir / "streams.csv"
    if path.exists():
        cols = read_csv_columns(path, STREAM_COLUMNS)
        return {str(s): {k: _count(cols[k][i], f"{path}: row {i + 2} {k}") for k in ("used", "gated", "late")}
                for i, s in enumerate(cols["stream"])}
    path = run_dir / "summary.json"
    if path.exists():
        summary = read_json(path)
        streams = summary.get("streams") if isinstance(summary, dict) else None
        if isinstance(streams, dict):
            for s, v in streams.items():
                if not isinstance(v, dict):
                    raise InputError(f"{path}: streams.{s} is not a mapping of counts")
            return {str(s): {k: _count(v.get(k, 0), f"{path}: streams.{s}.{k}") for k in ("used", "gated", "late")}
                    for s, v in streams.items()}
    return None


def table2_rows(metrics: Any) -> dict[str, dict] | None:
    """``{label: blocks}`` from a ``metrics.json`` content (either form), or None."""
    if not isinstance(metrics, dict) or not isinstance(metrics.get("table2"), dict):
        return None
    t2 = metrics["table2"]
    if "x" in t2 and isinstance(t2["x"], dict) and "rmse" in t2["x"]:
        return {"this run": t2}
    return t2


def columns_xyz(cols: dict[str, np.ndarray], prefix: str) -> np.ndarray | None:
    """(N, 3) of ``prefix_x, prefix_y, prefix_z`` when all are present, else None."""
    names = [f"{prefix}_{a}" for a in _XYZ]
    if not all(n in cols and cols[n].dtype.kind == "f" for n in names):
        return None
    return np.column_stack([cols[n] for n in names])
