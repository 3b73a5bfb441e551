"""``uavpose export-reference LOG --out DIR``: PX4's own estimate and GPS as TUM files (docs/design.md 9.1).

Writes, into an output folder built atomically (:mod:`uavpose.io.output_folder`):

* ``attitude.tum``: ``vehicle_attitude`` as ``q_WB`` (W ENU, B FLU) at its stamps, position
  columns 0 (attitude only: for ``uavpose eval --attitude-only``);
* ``pose.tum`` (when PX4's local position is valid somewhere): ``vehicle_local_position`` in ENU
  at its stamps with the attitude slerped there;
* ``gps.tum`` (with a 3-D fix): GPS positions in ENU about the first fix, attitude identity (GPS
  measures none: evaluate its positions only);
* ``reference.json``: what was written (topics, counts, rates, spans), the frame conversion,
  the time base, what PX4's yaw is referred to, the first fix and the WMM declination there.

Stamps are the log's seconds since boot, the clock ``uavpose run`` writes for a ULog.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..io.output_folder import output_folder
from ..io.px4_reference import FRAME_CONVERSION, GPS_TOPICS, Px4Reference, read_px4_reference
from ..io.trajectory import Trajectory, write_tum
from .declination import wmm_declination_deg
from .run_folder import write_json


def _describe(traj: Trajectory, topics: str) -> dict:
    t = traj.t_ns() * 1e-9
    rate = float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else 0.0
    return {"topics": topics, "poses": len(traj), "rate_hz": rate, "span_s": [float(t[0]), float(t[-1])]}


def _yaw_reference(ref: Px4Reference) -> dict:
    decl = ref.params.get("EKF2_MAG_DECL")
    out: dict = {"north": "true", "px4_EKF2_MAG_DECL_deg": decl, "px4_EKF2_DECL_TYPE": ref.params.get("EKF2_DECL_TYPE"),
                 "how": "PX4's EKF2 turns its magnetometer heading by a declination: EKF2_MAG_DECL (saved from an "
                        "earlier GPS fix) until a GPS fix, then, with EKF2_DECL_TYPE bit 0, its own table's value there"}
    if ref.first_fix is not None:
        f = ref.first_fix
        out["first_gps_fix"] = {"lat_deg": f.lat_deg, "lon_deg": f.lon_deg, "alt_m": f.alt_m, "t_s": f.t_ns * 1e-9,
                                "utc_s": f.utc_s}
        try:
            d_deg, model = wmm_declination_deg(f)
            out["wmm_declination_deg"], out["wmm_model"] = d_deg, model
        except InputError as e:
            out["wmm_declination_deg"], out["wmm_model"] = None, str(e)
    return out


def export_reference(log_path: str | Path, out_dir: str | Path, overwrite: bool = False) -> dict:
    """Write the reference folder of a PX4 ULog (module docstring); returns ``reference.json``'s content."""
    log_path = Path(log_path)
    with output_folder(out_dir, [log_path], overwrite) as tmp:
        ref = read_px4_reference(log_path)
        summary = _summary(ref, log_path)
        write_tum(ref.attitude, tmp / "attitude.tum")
        if ref.pose is not None:
            write_tum(ref.pose, tmp / "pose.tum")
        if ref.gps is not None:
            write_tum(ref.gps, tmp / "gps.tum")
        write_json(tmp / "reference.json", summary)
    return summary


def _summary(ref: Px4Reference, log_path: Path) -> dict:
    """``reference.json``'s content."""
    files = {"attitude.tum": _describe(ref.attitude, "vehicle_attitude")}
    if ref.pose is not None:
        files["pose.tum"] = _describe(ref.pose, "vehicle_local_position + vehicle_attitude (slerped)")
    if ref.gps is not None:
        files["gps.tum"] = _describe(ref.gps, ref.reports["gps"]["topic"])
    absent = []
    if "vehicle_local_position" not in ref.reports:
        absent.append("vehicle_local_position")
    elif ref.pose is None:
        absent.append("pose.tum: no vehicle_local_position row both valid (xy_valid, z_valid) and inside the attitude's span")
    if "gps" not in ref.reports:
        absent.append(" / ".join(GPS_TOPICS))
    elif ref.gps is None:
        absent.append("gps.tum: no 3-D GPS fix")
    summary = {"source": str(log_path), "files": files, "not_written": absent,
               "frames": FRAME_CONVERSION,
               "time": "TUM stamps: the log's seconds since boot (as uavpose run writes a ULog's trajectory)",
               "attitude_tum_position": "0 (attitude only)", "gps_tum_attitude": "identity (GPS measures no attitude)",
               "yaw_reference": _yaw_reference(ref), "reports": ref.reports}
    return summary


__all__ = ["export_reference"]
