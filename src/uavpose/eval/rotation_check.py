"""The VO's relative rotations against the integrated gyro, without ground truth (issue 15).

Over a short window the integrated gyro is far better than any VO (0.01 deg/s/sqrt(Hz) white and a
bias of degrees per hour against a VO's tenths of a degree), so where no truth exists the
difference measures the VO. For every tracked frame ``i`` and the first tracked frame ``j`` of the
same segment at least ``window_s`` later (within ``window_s + max_extra_s``):

    R_vo   = R_VC(t_i)^T R_VC(t_j)                      (the VO's camera rotation over the window)
    R_gyro = R_BC^T R_B(t_i + t_d) B(t_j + t_d) R_BC     (the gyro's, ``t_d`` the camera-IMU offset)
    error  = |Log(R_vo^T R_gyro)|  [deg]

``t_d`` is the filter's (docs/design.md 3.9: the frame stamped ``t`` shows IMU time ``t + t_d``),
given or estimated (:func:`estimate_time_offset`: the offset on a grid that minimises the median
error; the gyro integrated once). The VO must not have used the gyro in a cost
(``uavpose.vo`` uses it only as a start), else this check is circular.
"""

from __future__ import annotations

import numpy as np

from ..geometry import quats_to_rots, so3_log
from ..vo.gyro import GyroPrior


def _windows(t_s: np.ndarray, segment: np.ndarray, window_s: float, max_extra_s: float) -> tuple[np.ndarray, np.ndarray]:
    j = np.searchsorted(t_s, t_s + window_s - 1e-9)
    i = np.arange(len(t_s))
    ok = j < len(t_s)
    i, j = i[ok], j[ok]
    ok = (segment[i] == segment[j]) & (t_s[j] - t_s[i] <= window_s + max_extra_s)
    return i[ok], j[ok]


def vo_gyro_rotation_errors(t_s: np.ndarray, q_VC: np.ndarray, segment: np.ndarray, imu_t_s: np.ndarray,
                            gyro_rad_s: np.ndarray, R_BC: np.ndarray, time_offset_s: float = 0.0,
                            window_s: float = 1.0, max_extra_s: float = 0.2) -> dict:
    """Errors of the VO's rotation over ``window_s`` windows against the gyro's (module docstring).

    ``t_s``, ``q_VC`` (wxyz), ``segment``: the VO's tracked frames on the IMU's clock up to
    ``time_offset_s``. Returns median, 95th percentile, mean and max error [deg], the mean true
    (gyro) rotation per window [deg], the number of windows and the per-window errors."""
    g = GyroPrior(imu_t_s, gyro_rad_s, R_BC, time_offset_s)
    return _errors(np.asarray(t_s, float), quats_to_rots(np.asarray(q_VC, float)), np.asarray(segment), g, window_s,
                   max_extra_s)


def _errors(t: np.ndarray, R: np.ndarray, seg: np.ndarray, g: GyroPrior, window_s: float, max_extra_s: float) -> dict:
    time_offset_s = g.offset
    i, j = _windows(t, seg, window_s, max_extra_s)
    inside = np.array([g.covers(t[a]) and g.covers(t[b]) for a, b in zip(i, j)], bool)
    i, j = i[inside], j[inside]
    if len(i) == 0:
        return {"windows": 0, "median_deg": float("nan"), "p95_deg": float("nan"), "mean_deg": float("nan"),
                "max_deg": float("nan"), "gyro_rotation_mean_deg": float("nan"), "time_offset_s": time_offset_s,
                "errors_deg": np.zeros(0)}
    err = np.empty(len(i))
    rot = np.empty(len(i))
    for n, (a, b) in enumerate(zip(i, j)):
        R_vo = R[a].T @ R[b]
        R_g = g.rotation(t[a], t[b])
        err[n] = np.degrees(np.linalg.norm(so3_log(R_vo.T @ R_g)))
        rot[n] = np.degrees(np.linalg.norm(so3_log(R_g)))
    return {"windows": int(len(i)), "median_deg": float(np.median(err)), "p95_deg": float(np.percentile(err, 95)),
            "mean_deg": float(err.mean()), "max_deg": float(err.max()), "gyro_rotation_mean_deg": float(rot.mean()),
            "time_offset_s": float(time_offset_s), "errors_deg": err}


def estimate_time_offset(t_s: np.ndarray, q_VC: np.ndarray, segment: np.ndarray, imu_t_s: np.ndarray,
                         gyro_rad_s: np.ndarray, R_BC: np.ndarray, offsets_s: np.ndarray | None = None,
                         window_s: float = 1.0) -> tuple[float, dict]:
    """The camera-IMU offset of ``offsets_s`` (default -150..150 ms by 5 ms) with the least median
    error, and :func:`vo_gyro_rotation_errors` at it."""
    grid = np.arange(-0.15, 0.1501, 0.005) if offsets_s is None else np.asarray(offsets_s, float)
    g = GyroPrior(imu_t_s, gyro_rad_s, R_BC)
    t, R, seg = np.asarray(t_s, float), quats_to_rots(np.asarray(q_VC, float)), np.asarray(segment)
    best: tuple[float, dict] | None = None
    for d in grid:
        r = _errors(t, R, seg, g.with_offset(float(d)), window_s, 0.2)
        if r["windows"] and (best is None or r["median_deg"] < best[1]["median_deg"]):
            best = (float(d), r)
    if best is None:
        return 0.0, _errors(t, R, seg, g, window_s, 0.2)
    return best


__all__ = ["vo_gyro_rotation_errors", "estimate_time_offset"]
