"""The monocular front end in the loop: rendered frames of a simulated flight through ``uavpose.vo``
(docs/design.md sections 1, 7, 9 and 12).

A simulated :class:`~uavpose.dataset.Dataset` carries the true body poses. :func:`render_frames`
renders grey frames (the calibration's camera and ``T_BC``) from the true camera poses at the VO
rate, lazily, one at a time; :func:`run_frontend` pushes them through
:class:`uavpose.vo.VisualOdometry` keeping only the poses (render -> process -> pose), and
:func:`frontend_dataset` puts the resulting :class:`~uavpose.dataset.VoStream` in place of the VO
emulator's. :func:`vo_alone_accuracy` scores the VO alone (Sim(3)-aligned ATE against the true
camera poses, as a fraction of the path). :func:`write_asl_with_images` writes a simulated
recording with its frames in ``cam0/`` (EuRoC layout), streaming the PNGs;
:func:`~uavpose.vo.images.vo_from_images` (the front end on a dataset's own images, ``uavpose run``) lives
in :mod:`uavpose.vo.images` and is re-exported here.

The rendered world (:func:`uavpose.sim.render.make_world`) has its ground at ``z = 0``; the
simulation's W has its origin at the body at alignment and the ground at ``meta["ground_z_m"]``, so
camera poses are lifted by ``-ground_z_m`` before rendering. The ground texture tiles the plane
(the paper's flight is ~150 m long, the texture 60 m). Boxes near the take-off point are removed
(the vehicle stands there).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ..dataset import CameraModel, Dataset, VoStream
from ..errors import InputError
from ..eval.alignment import Alignment, align
from ..eval.metrics import ate
from ..io.trajectory import Trajectory
from ..geometry import quats_to_rots, rots_to_quats
from ..io.output_folder import output_folder
from ..io.png import encode_png_gray
from .render import World, make_world, render_frame
from ..vo import VoConfig, run_vo
from ..vo.gyro import GyroPrior
from ..vo.images import vo_from_images

_STREAM_RENDER = 5  # the renderer's noise generator: SeedSequence([seed, 5]) (the sensors use 1-4)


@dataclass(frozen=True)
class FrontendConfig:
    """Rendering and VO settings of the front end in the loop."""

    rate_hz: float = 25.0  # camera rate [Hz]; must divide the IMU rate
    start: str = "takeoff"  # first frame at the start of the climb (as the VO emulator) or "zero"
    world_seed: int | None = None  # seed of the rendered world; None: the simulation's seed
    clear_radius_m: float = 3.0  # boxes within this horizontal distance of the take-off point are removed [m]
    noise_sigma: float = 1.5  # Gaussian pixel noise [grey levels]
    exposure_jitter: float = 0.0  # relative gain standard deviation per frame [-]
    blur_px: int = 0  # horizontal motion blur [px] (0: none)
    gyro_prior: bool = True  # the simulated gyro (and T_BC) as the VO's rotation prior (uavpose.vo.gyro)
    vo: VoConfig = field(default_factory=VoConfig)


def frame_indices(ds: Dataset, cfg: FrontendConfig) -> np.ndarray:
    """Indices into ``ds.truth`` of the frame instants: every ``imu_rate / rate_hz``-th truth sample,
    from the start of the climb (the first grid instant at or after ``phases.static[1]``) or 0."""
    tr = _truth(ds)
    rate = 1.0 / float(np.median(np.diff(tr.t_s)))
    ratio = rate / cfg.rate_hz
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise InputError(f"frontend.rate_hz: {cfg.rate_hz} Hz must divide the truth rate {rate:.3f} Hz")
    stride = int(round(ratio))
    if cfg.start not in ("takeoff", "zero"):
        raise InputError(f"frontend.start: expected 'takeoff' or 'zero', got {cfg.start!r}")
    first = 0
    if cfg.start == "takeoff":
        t_climb = float(ds.meta.get("phases", {}).get("static", [0.0, 0.0])[1])
        k = int(np.searchsorted(tr.t_s, t_climb - 1e-9))
        first = int(np.ceil(k / stride - 1e-9)) * stride
    return np.arange(first, len(tr.t_s), stride)


def camera_poses(ds: Dataset, idx: np.ndarray) -> np.ndarray:
    """True ``T_WC`` (N, 4, 4) of the camera at truth samples ``idx`` (``T_WB T_BC``)."""
    tr = _truth(ds)
    R_WB = quats_to_rots(tr.q_WB[idx])
    T_BC = ds.calib.T_BC
    T = np.tile(np.eye(4), (len(idx), 1, 1))
    T[:, :3, :3] = R_WB @ T_BC[:3, :3]
    T[:, :3, 3] = tr.p_WB[idx] + R_WB @ T_BC[:3, 3]
    return T


def frontend_world(ds: Dataset, cfg: FrontendConfig) -> World:
    """The rendered world of a simulated dataset: :func:`make_world` of the seed, tiled ground,
    no box within ``clear_radius_m`` of the take-off point (W origin)."""
    seed = int(ds.meta.get("seed", 0)) if cfg.world_seed is None else int(cfg.world_seed)
    world = make_world(seed, wrap=True)
    b = world.boxes
    if len(b):
        # nearest point of each box footprint to the origin
        dx = np.maximum(np.maximum(b[:, 0], -b[:, 3]), 0.0)
        dy = np.maximum(np.maximum(b[:, 1], -b[:, 4]), 0.0)
        world = dataclasses.replace(world, boxes=b[np.hypot(dx, dy) > cfg.clear_radius_m])
    return world


def render_frames(ds: Dataset, cfg: FrontendConfig | None = None, world: World | None = None,
                  idx: np.ndarray | None = None, timing: dict | None = None) -> Iterator[tuple[float, np.ndarray]]:
    """(t_s, grey uint8 frame) at the frame instants, rendered one at a time (nothing kept).

    ``timing`` (a dict), when given, accumulates ``render_s`` and ``frames``."""
    cfg = cfg or FrontendConfig()
    cam = _camera(ds)
    world = world or frontend_world(ds, cfg)
    idx = frame_indices(ds, cfg) if idx is None else np.asarray(idx)
    T_WC = camera_poses(ds, idx)
    T_WC[:, 2, 3] -= float(ds.meta.get("ground_z_m", 0.0))  # the world's ground is z = 0
    rng = np.random.default_rng(np.random.SeedSequence([int(ds.meta.get("seed", 0)), _STREAM_RENDER]))
    t_s = ds.truth.t_s[idx]
    for t, T in zip(t_s, T_WC):
        t0 = time.perf_counter()
        img = render_frame(T, cam, world, rng, cfg.noise_sigma, cfg.exposure_jitter, cfg.blur_px)
        if timing is not None:
            timing["render_s"] = timing.get("render_s", 0.0) + time.perf_counter() - t0
            timing["frames"] = timing.get("frames", 0) + 1
        yield float(t), img


def run_frontend(ds: Dataset, cfg: FrontendConfig | None = None, idx: np.ndarray | None = None) -> tuple[VoStream, dict]:
    """Render and track every frame; returns the VO stream (tracked frames) and a summary
    (``uavpose.vo.run_vo``'s, plus ``render_ms_mean``, ``fps`` of the VO alone and ``wall_s``)."""
    cfg = cfg or FrontendConfig()
    timing: dict = {}
    t0 = time.perf_counter()
    gyro = GyroPrior(ds.imu.t_s, ds.imu.gyro_rad_s, ds.calib.T_BC) if cfg.gyro_prior else None
    stream, summary = run_vo(render_frames(ds, cfg, idx=idx, timing=timing), _camera(ds), cfg.vo, gyro)
    wall = time.perf_counter() - t0
    n = max(timing.get("frames", 0), 1)
    summary["render_ms_mean"] = 1e3 * timing.get("render_s", 0.0) / n
    summary["fps"] = 1e3 / summary["ms_total_mean"] if summary["ms_total_mean"] > 0 else 0.0
    summary["wall_s"] = wall
    summary["segment_of_tracked"] = {str(s): int((stream.segment == s).sum()) for s in np.unique(stream.segment)}
    return stream, summary


def frontend_dataset(ds: Dataset, cfg: FrontendConfig | None = None) -> tuple[Dataset, dict]:
    """``ds`` with its VO replaced by the front end's (image times, no latency), and the summary
    with the VO-alone accuracy (:func:`vo_alone_accuracy`) under ``"accuracy"``."""
    stream, summary = run_frontend(ds, cfg)
    if len(stream) == 0:
        raise InputError(f"{ds.name}: the VO front end tracked no frame ({summary['frames_read']} rendered)")
    summary["accuracy"] = acc = vo_alone_accuracy(ds, stream)
    # the emulator's lambda and T_WV do not describe this VO: the Sim(3) fit of its first segment does
    meta = {**ds.meta, "vo_source": "uavpose.vo front end on rendered frames", "vo_start_s": float(stream.t_s[0]),
            "vo_time_offset_s": 0.0,  # stamped at the images' times: sim.vo.time_offset_s is the emulator's
            "scale_truth": acc["sim3_scale_m_per_unit"], "T_WV_truth": acc["T_WV_sim3"],
            "scale_truth_source": "Sim(3) fit of the VO's first segment to the true camera positions"}
    return dataclasses.replace(ds, vo=stream, meta=meta), summary


def vo_alone_accuracy(ds: Dataset, stream: VoStream) -> dict:
    """VO alone against the true camera poses, per segment: Sim(3) (Umeyama with scale) alignment
    of the positions, ATE of position [m] and attitude [deg], the true camera path over the
    segment [m] and the ATE RMSE as a percentage of it. Top-level figures are segment 0's."""
    tr = _truth(ds)
    i = np.searchsorted(tr.t_s, stream.t_s)
    i = np.clip(i, 0, len(tr.t_s) - 1)
    if np.abs(tr.t_s[i] - stream.t_s).max(initial=0.0) > 1e-6:
        raise InputError(f"{ds.name}: VO stamps are not on the truth's instants")
    T_WC = camera_poses(ds, i)
    out: dict = {"segments": {}}
    for s in np.unique(stream.segment):
        sel = stream.segment == s
        if sel.sum() < 3:
            out["segments"][str(int(s))] = {"frames": int(sel.sum())}
            continue
        est = Trajectory(stream.t_s[sel], stream.p_VC[sel], stream.q_VC[sel])
        gt = Trajectory(stream.t_s[sel], T_WC[sel, :3, 3], rots_to_quats(T_WC[sel, :3, :3]))
        try:
            est_a, al = align(est, gt, "sim3")
            method = "sim3"
        except InputError:  # positions on a line (the vertical take-off): rotation from the attitudes
            al = _sim3_from_attitudes(est, gt)
            est_a, method = al.apply(est), "sim3, rotation from attitudes (positions degenerate)"
        a = ate(est_a, gt)
        path = float(np.linalg.norm(np.diff(gt.p, axis=0), axis=1).sum())
        rmse = a["trans"]["rmse"]
        out["segments"][str(int(s))] = {
            "frames": int(sel.sum()), "t_s": [float(est.t_s[0]), float(est.t_s[-1])],
            "ate_sim3_m": rmse, "ate_sim3_max_m": a["trans"]["max"], "ate_rot_deg": a["rot_deg"]["rmse"],
            "path_m": path, "ate_percent": 100.0 * rmse / path if path > 0 else float("nan"),
            "sim3_scale_m_per_unit": float(al.s), "T_WV_sim3": _pose(al.R, al.t).tolist(), "alignment": method}
    first = out["segments"].get(str(int(stream.segment.min())), {}) if len(stream) else {}
    for k in ("ate_sim3_m", "path_m", "ate_percent", "ate_rot_deg", "sim3_scale_m_per_unit", "T_WV_sim3"):
        out[k] = first.get(k)
    return out


def _sim3_from_attitudes(est: Trajectory, gt: Trajectory) -> Alignment:
    """Sim(3) with ``R`` the chordal mean of ``R_gt R_estᵀ``, then ``s, t`` by least squares."""
    M = np.einsum("nij,nkj->ik", gt.rotations(), est.rotations())
    u, _, vt = np.linalg.svd(M)
    R = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    x = est.p @ R.T
    dx, dy = x - x.mean(axis=0), gt.p - gt.p.mean(axis=0)
    s = float(np.sum(dx * dy) / max(np.sum(dx * dx), 1e-300))
    return Alignment("sim3", R, gt.p.mean(axis=0) - s * x.mean(axis=0), s)


def frontend_metrics(summary: dict) -> dict:
    """The ``vo_frontend`` block of a demo's metrics.json."""
    acc = summary.get("accuracy", {})
    return {"ate_sim3_m": acc.get("ate_sim3_m"), "path_m": acc.get("path_m"), "ate_percent": acc.get("ate_percent"),
            "ate_rot_deg": acc.get("ate_rot_deg"), "frames": summary["frames_read"], "tracked": summary["tracked"],
            "lost": summary["lost"], "not_initialized": summary["not_initialized"], "segments": summary["segments"],
            "segment_of_tracked": summary.get("segment_of_tracked"), "fps": summary.get("fps"),
            "render_ms_mean": summary.get("render_ms_mean"), "wall_s": summary.get("wall_s"),
            "ms_per_frame_mean": summary.get("ms_per_frame_mean"), "per_segment": acc.get("segments")}


# ------------------------------------------------------------------------------- images on disk


def write_asl_with_images(ds: Dataset, path: str | Path, cfg: FrontendConfig | None = None,
                          overwrite: bool = False) -> dict:
    """``ds`` as ``path/mav0/...`` (:func:`uavpose.io.asl_write.write_mav0`) plus rendered frames in
    ``cam0/data/<t_ns>.png`` and ``cam0/data.csv``, streamed (one frame in memory at a time).
    One output folder (:func:`uavpose.io.output_folder.output_folder`). Returns counts."""
    from ..io.asl_write import write_mav0
    from ..io.asl_yaml import camera_fields, sensor_yaml

    cfg = cfg or FrontendConfig()
    path = Path(path)
    lines = ["#timestamp [ns],filename"]

    def write(tmp: Path) -> None:
        mav0 = tmp / "mav0"
        write_mav0(ds, mav0)
        cam0 = mav0 / "cam0"
        (cam0 / "data").mkdir(parents=True, exist_ok=True)
        for t, img in render_frames(ds, cfg):
            t_ns = int(ds.t0_ns) + int(round(t * 1e9))
            (cam0 / "data" / f"{t_ns}.png").write_bytes(encode_png_gray(img))
            lines.append(f"{t_ns},{t_ns}.png")
        (cam0 / "data.csv").write_text("\n".join(lines) + "\n")
        (cam0 / "sensor.yaml").write_text(sensor_yaml("camera", "camera (uavpose, rendered frames)", ds.calib.T_BC,
                                                      camera_fields(_camera(ds)), True))

    with output_folder(path, overwrite=overwrite) as tmp:
        write(tmp)
    return {"frames": len(lines) - 1, "imu": len(ds.imu), "vo": len(ds.vo) if ds.vo is not None else 0}


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def _truth(ds: Dataset):
    if ds.truth is None:
        raise InputError(f"{ds.name}: the front end in the loop needs the true poses (a simulated dataset)")
    return ds.truth


def _camera(ds: Dataset) -> CameraModel:
    cam = ds.calib.camera
    if cam is None:
        raise InputError(f"{ds.name}: calibration has no camera model")
    if any(abs(k) > 0 for k in cam.distortion):
        raise InputError(f"{ds.name}: rendered frames are ideal pinhole images; the camera has distortion {cam.distortion}")
    return cam


__all__ = ["FrontendConfig", "frame_indices", "camera_poses", "frontend_world", "render_frames", "run_frontend",
           "frontend_dataset", "vo_alone_accuracy", "frontend_metrics", "write_asl_with_images", "vo_from_images"]
