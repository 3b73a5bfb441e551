"""Filter consistency: NEES of pose and full state, NIS per measurement type, chi-square bounds.

Error convention is the filter's (docs/design.md 2 and 3): truth = estimate ⊕ error, position,
velocity and biases additive, attitude a local right perturbation ``R_gt = R_est Exp(dθ)``.
Error-state order ``[δp, δθ, δv, δb_a, δb_g]`` (``eskf.Idx``), so a 6x6 pose covariance is the
``[δp, δθ]`` block of P.

NEES ``εᵀ P⁻¹ ε`` of a consistent filter is χ²(d); its average over N independent samples or runs
lies in :func:`chi2_bounds` with the stated probability (Bar-Shalom, Li, Kirubarajan 2001, 5.4).
The NIS of the updates a χ² gate accepted is a χ²(d) cut at the gate: :func:`gated_chi2_bounds`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.special import chdtr, gammaincinv  # not scipy.stats: its import alone takes 0.5 s

from ..errors import InputError
from ..geometry import quats_mul, quats_to_rotvecs


def _rows(name: str, a: Any, width: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    a = a[None, :] if a.ndim == 1 else a
    if a.ndim != 2 or a.shape[1] != width:
        raise InputError(f"consistency: {name} must be (N, {width}), got {np.shape(a)}")
    return a


def attitude_error(q_est: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """``dθ = Log(R_estᵀ R_gt)`` (N, 3) [rad]: the local right error ``R_gt = R_est Exp(dθ)``."""
    q_est, q_gt = _rows("q_est", q_est, 4), _rows("q_gt", q_gt, 4)
    conj = q_est * np.array([1.0, -1.0, -1.0, -1.0])
    return quats_to_rotvecs(quats_mul(conj, q_gt))


def pose_error_vector(p_est: np.ndarray, q_est: np.ndarray, p_gt: np.ndarray, q_gt: np.ndarray) -> np.ndarray:
    """Pose error ``[δp, δθ]`` (N, 6): ``δp = p_gt − p_est`` [m], ``δθ = Log(R_estᵀ R_gt)`` [rad]."""
    p_est, p_gt = _rows("p_est", p_est, 3), _rows("p_gt", p_gt, 3)
    if len(p_est) != len(p_gt):
        raise InputError(f"consistency: {len(p_est)} estimates but {len(p_gt)} truths")
    return np.column_stack([p_gt - p_est, attitude_error(q_est, q_gt)])


def _field(obj: Any, *names: str) -> Any:
    for name in names:
        if isinstance(obj, Mapping) and name in obj:
            return obj[name]
        if not isinstance(obj, Mapping) and getattr(obj, name, None) is not None:
            return getattr(obj, name)
    return None


def state_error_vector(est: Any, truth: Any) -> np.ndarray:
    """Full error ``[δp, δθ, δv, δb_a, δb_g]`` (N, 15) between two states of (N,) samples.

    ``est`` and ``truth`` are objects or mappings with ``p_WB``, ``q_WB``, ``v_WB``, ``b_a``, ``b_g``
    (as ``eskf.NominalState`` and ``dataset.Truth``); raises when the truth lacks v or biases.
    """
    pose = pose_error_vector(_field(est, "p_WB"), _field(est, "q_WB"), _field(truth, "p_WB"), _field(truth, "q_WB"))
    n, parts = len(pose), [pose]
    for name in ("v_WB", "b_a", "b_g"):
        e, t = _field(est, name), _field(truth, name)
        if e is None or t is None:
            raise InputError(f"consistency: full-state NEES needs {name} in estimate and truth")
        e, t = _rows(f"est.{name}", e, 3), _rows(f"truth.{name}", t, 3)
        if len(e) != n or len(t) != n:
            raise InputError(f"consistency: {name} has {len(e)}/{len(t)} rows, expected {n}")
        parts.append(t - e)
    return np.column_stack(parts)


def nees(err: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``εᵢᵀ Pᵢ⁻¹ εᵢ`` (N,) for errors (N, d) and covariances (N, d, d), by Cholesky solves."""
    err = np.asarray(err, dtype=float)
    P = np.asarray(P, dtype=float)
    err = err[None, :] if err.ndim == 1 else err
    P = P[None] if P.ndim == 2 else P
    n, d = err.shape
    if P.shape != (n, d, d):
        raise InputError(f"nees: covariances must be ({n}, {d}, {d}) for errors {err.shape}, got {P.shape}")
    if not (np.isfinite(err).all() and np.isfinite(P).all()):
        raise InputError("nees: non-finite error or covariance")
    try:
        low = np.linalg.cholesky(0.5 * (P + np.swapaxes(P, 1, 2)))
    except np.linalg.LinAlgError as e:
        raise InputError("nees: a covariance is not positive definite") from e
    w = np.linalg.solve(low, err[:, :, None])[:, :, 0]
    return np.sum(w * w, axis=1)


def chi2_ppf(q: Any, dof: Any) -> Any:
    """χ²(dof) quantile at probability ``q`` (0 < q < 1): the formula of ``scipy.stats.chi2.ppf``,
    2 γ⁻¹(dof/2, q), to the last bit (tests/eval/test_consistency.py)."""
    return 2.0 * gammaincinv(np.asarray(dof) / 2.0, q)


def chi2_bounds(dof: int, n_runs: int, prob: float = 0.95) -> tuple[float, float]:
    """Two-sided ``prob`` interval of the average of ``n_runs`` χ²(dof) values."""
    if dof < 1 or n_runs < 1 or not 0.0 < prob < 1.0:
        raise InputError(f"chi2_bounds: need dof >= 1, n_runs >= 1, 0 < prob < 1 (got {dof}, {n_runs}, {prob})")
    lo, hi = chi2_ppf(np.array([(1.0 - prob) / 2.0, (1.0 + prob) / 2.0]), dof * n_runs) / n_runs
    return float(lo), float(hi)


def gated_chi2_bounds(dof: int, n: int, prob: float = 0.95, gate_probability: float | None = None) -> tuple[float, float]:
    """Two-sided ``prob`` interval of the average of ``n`` χ²(dof) values that passed a χ² gate
    of probability ``gate_probability`` (the values cut at its quantile; None: no gate, exactly
    :func:`chi2_bounds`). The sum of n cut values is taken as the gamma of the same mean and
    variance, which is the χ²(n dof) itself without a gate.

    Why: a consistent filter's accepted NIS averages below dof (6-dof VO at a 0.999 gate: 5.981),
    and over 29,000 updates the ungated interval [5.96, 6.04] is nearly missed by it."""
    if gate_probability is None:
        return chi2_bounds(dof, n, prob)
    if dof < 1 or n < 1 or not 0.0 < prob < 1.0 or not 0.0 < gate_probability < 1.0:
        raise InputError(f"gated_chi2_bounds: need dof >= 1, n >= 1, 0 < prob, gate < 1 (got {dof}, {n}, {prob}, {gate_probability})")
    c = chi2_ppf(gate_probability, dof)
    m1 = dof * chdtr(dof + 2, c) / gate_probability  # the χ²(dof + 2) cdf at c
    m2 = dof * (dof + 2) * chdtr(dof + 4, c) / gate_probability
    var = m2 - m1 * m1
    shape, scale = n * m1 * m1 / var, var / m1
    lo, hi = gammaincinv(shape, np.array([(1.0 - prob) / 2.0, (1.0 + prob) / 2.0])) * scale / n  # gamma.ppf
    return float(lo), float(hi)


def nees_summary(values: np.ndarray, dof: int, prob: float = 0.95) -> dict:
    """Average NEES, its ``prob`` bounds for that many samples, and the fraction of samples inside
    the single-sample bounds (expected ≈ prob for a consistent filter)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise InputError("nees_summary: no NEES values")
    lo1, hi1 = chi2_bounds(dof, 1, prob)
    lo, hi = chi2_bounds(dof, values.size, prob)
    mean = float(np.mean(values))
    return {
        "dof": int(dof),
        "n": int(values.size),
        "mean": mean,
        "bounds": [lo, hi],
        "mean_inside": bool(lo <= mean <= hi),
        "fraction_inside_single": float(np.mean((values >= lo1) & (values <= hi1))),
    }


def anees_over_runs(values: np.ndarray, dof: int, prob: float = 0.95) -> dict:
    """Bar-Shalom's N-run check: ``values`` (N runs, K times) of NEES (or NIS), NaN where a run
    has no sample. At each time the average over the runs there should lie in the two-sided ``prob``
    interval of a chi-square(dof N)/N; a consistent filter has about ``prob`` of the times inside.

    Why per time and not one pooled mean: a run's errors are correlated in time, so its NEES
    samples are not independent, and the pooled interval (``chi2_bounds(dof, N K)``) is far
    too narrow for them (tests/eval: it rejects an exactly consistent Kalman filter on a slow
    random walk in 78 % of trials)."""
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.size == 0:
        raise InputError(f"anees_over_runs: values must be (runs, times), got {np.shape(v)}")
    n = np.sum(np.isfinite(v), axis=0)
    keep = n > 0
    if not keep.any():
        raise InputError("anees_over_runs: no NEES values")
    a = np.nanmean(v[:, keep], axis=0)
    n = n[keep]
    lo = chi2_ppf((1.0 - prob) / 2.0, dof * n) / n
    hi = chi2_ppf((1.0 + prob) / 2.0, dof * n) / n
    runs = int(n.max())
    return {
        "dof": int(dof),
        "runs": runs,
        "times": int(keep.sum()),
        "anees": a,
        "bounds_full": list(chi2_bounds(dof, runs, prob)),  # the interval where all runs have a sample
        "fraction_inside": float(np.mean((a >= lo) & (a <= hi))),
        "fraction_below": float(np.mean(a < lo)),
        "fraction_above": float(np.mean(a > hi)),
        "mean": float(np.mean(a)),
    }


def _record_dof(rec: Any) -> int:
    dof = _field(rec, "dof")
    if dof is None:
        r = _field(rec, "r")
        if r is None:
            raise InputError("nis_summary: a record has neither dof nor r")
        dof = np.size(r)
    return int(dof)


def nis_summary(records: Iterable[Any], prob: float = 0.95, gate_probability: float | None = None) -> dict[str, dict]:
    """Per measurement type: counts, accepted/gated, mean NIS of accepted updates and its bounds
    (:func:`gated_chi2_bounds`: those of a χ² cut at the filter's gate when it is given).

    Records are dicts or objects with ``type`` (or ``kind``), ``nis``, ``accepted``, and ``dof``
    (or ``r``); ``t``/``t_s``, ``S`` are not needed. Types with several dofs are split by dof.
    """
    groups: dict[str, list[tuple[float, bool, int]]] = {}
    for k, rec in enumerate(records):
        kind, nis_value = _field(rec, "type", "kind"), _field(rec, "nis")
        if kind is None or nis_value is None:
            raise InputError(f"nis_summary: record {k} lacks type or nis")
        accepted = _field(rec, "accepted")
        groups.setdefault(str(kind), []).append((float(nis_value), bool(accepted), _record_dof(rec)))
    out = {}
    for kind, rows in sorted(groups.items()):
        nis_all = np.array([r[0] for r in rows])
        acc = np.array([r[1] for r in rows])
        dofs = {r[2] for r in rows}
        dof = max(dofs)
        row: dict = {"dof": dof, "n": len(rows), "accepted": int(acc.sum()), "gated": int((~acc).sum())}
        if acc.any() and len(dofs) == 1:
            row |= {"mean_nis": float(np.mean(nis_all[acc])),
                    "bounds": list(gated_chi2_bounds(dof, int(acc.sum()), prob, gate_probability))}
            row["mean_inside"] = bool(row["bounds"][0] <= row["mean_nis"] <= row["bounds"][1])
        out[kind] = row
    return out


def anees_over_matched_runs(series: list[Mapping[str, Any]], dof: int, prob: float = 0.95) -> dict:
    """:func:`anees_over_runs` on one ``{"t_s", "values"}`` series per run, matched by time to 1 ms
    (without the per-time averages)."""
    grid = sorted({round(t, 3) for s in series for t in s["t_s"]})
    col = {t: j for j, t in enumerate(grid)}
    v = np.full((len(series), len(grid)), np.nan)
    for i, s in enumerate(series):
        for t, x in zip(s["t_s"], s["values"]):
            v[i, col[round(t, 3)]] = x
    r = anees_over_runs(v, dof, prob)
    return {k: r[k] for k in ("dof", "runs", "times", "bounds_full", "fraction_inside", "fraction_below", "fraction_above", "mean")}


def consistency_over_runs(per_run: list[Mapping[str, Any]], prob: float = 0.95,
                          gate_probability: float | None = None) -> dict:
    """Filter consistency averaged over runs, by Bar-Shalom's N-run check: at each snapshot time
    (NEES) or update time (NIS) the runs' average against chi-square(dof N)/N, and the fraction of
    times inside (about ``prob`` for a consistent filter). The NIS is also pooled per update type
    over all runs and times (a consistent filter's innovations are white, so the pooled mean is a
    sharper check), against the interval of a chi-square cut at the filter's gate
    (``gate_probability``: only accepted updates are counted). Matched by time to 1 ms.

    Each run: ``pose_nees`` and ``state_nees`` (``{"t_s", "values"}``, optional), ``nis`` (the
    rows of :func:`nis_summary`) and ``nis_series`` (per update type ``{"t_s", "values"}`` of the
    accepted NIS, optional)."""
    out: dict = {}
    for key, dof in (("pose_nees", 6), ("state_nees", 15)):
        series = [m[key] for m in per_run if key in m]
        if len(series) == len(per_run):
            out[key] = anees_over_matched_runs(series, dof, prob)
    out["nis"] = _pooled_nis(per_run, prob, gate_probability)
    return out


def _pooled_nis(per_run: list[Mapping[str, Any]], prob: float, gate_probability: float | None) -> dict:
    """Per update type: the accepted NIS pooled over the runs, and over time by the N-run check."""
    nis: dict = {}
    for m in per_run:
        for kind, row in m["nis"].items():
            if "mean_nis" in row:
                acc = nis.setdefault(kind, {"dof": row["dof"], "accepted": 0, "gated": 0, "sum": 0.0})
                acc["accepted"] += row["accepted"]
                acc["gated"] += row["gated"]
                acc["sum"] += row["mean_nis"] * row["accepted"]
    for kind, acc in nis.items():
        mean = acc.pop("sum") / acc["accepted"]
        lo, hi = gated_chi2_bounds(acc["dof"], acc["accepted"], prob, gate_probability)
        acc |= {"mean_nis": mean, "bounds": [lo, hi], "mean_inside": bool(lo <= mean <= hi)}
        series = [m["nis_series"][kind] for m in per_run if kind in m.get("nis_series", {})]
        if len(series) == len(per_run):
            acc["over_runs"] = anees_over_matched_runs(series, acc["dof"], prob)
    return nis
