"""Running the VO over a stream or a folder, and writing its trajectory (docs/design.md sections 9, 10).

``run_vo`` turns (t, image) pairs into a :class:`uavpose.dataset.VoStream` (tracked frames only:
camera pose in V, quaternion wxyz, segment id) and a summary. ``run_vo_folder`` reads an ASL
folder's cam0 or a folder of images sorted by name and writes ``vo.tum`` and ``vo_summary.json``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from ..dataset import CameraModel, VoStream
from ..errors import InputError
from ..geometry import rot_to_quat
from ..io.atomic import atomic_write_text
from ..io.output_folder import check_output_path, output_folder
from .config import VoConfig
from .gyro import GyroPrior
from .tracking import TrackingState, VisualOdometry

log = logging.getLogger(__name__)

STAGES = ("extract", "init", "track", "pose", "keyframe", "ba")
_IMAGE_EXT = (".png", ".jpg", ".jpeg", ".pgm", ".bmp", ".tif", ".tiff")


def run_vo(images: Iterable[tuple[float, np.ndarray]], camera: CameraModel,
           config: VoConfig | None = None, gyro: GyroPrior | None = None) -> tuple[VoStream, dict]:
    """Track every image; returns (VoStream of the tracked frames, summary dict).
    ``gyro``: the rotation prior of :mod:`uavpose.vo.gyro` (on the images' clock), or None."""
    vo = VisualOdometry(camera, config, gyro)
    t_s, p, q, seg = [], [], [], []
    counts = {s.name: 0 for s in TrackingState}
    stage_ms: dict[str, list[float]] = {s: [] for s in STAGES}
    total_ms: list[float] = []
    n_kf = 0
    for t, img in images:
        r = vo.process(float(t), img)
        counts[r.state.name] += 1
        n_kf += int(r.is_keyframe)
        for s in STAGES:
            stage_ms[s].append(r.timings_ms.get(s, 0.0))
        total_ms.append(sum(r.timings_ms.values()))
        if r.state == TrackingState.OK:
            t_s.append(r.t_s)
            p.append(r.T_VC[:3, 3])
            q.append(rot_to_quat(r.T_VC[:3, :3]))
            seg.append(r.segment)
    n = sum(counts.values())
    stream = VoStream(np.array(t_s, float), np.array(p, float).reshape(-1, 3), np.array(q, float).reshape(-1, 4),
                      np.array(seg, int))
    summary = {
        "frames_read": n,
        "tracked": counts["OK"],
        "lost": counts["LOST"],
        "not_initialized": counts["NOT_INITIALIZED"],
        "segments": int(len(set(seg))),
        "keyframes_inserted": n_kf,
        "ms_per_frame_mean": {s: float(np.mean(v)) if v else 0.0 for s, v in stage_ms.items()},
        "ms_per_frame_median": {s: float(np.median(v)) if v else 0.0 for s, v in stage_ms.items()},
        "ms_total_mean": float(np.mean(total_ms)) if total_ms else 0.0,
        "ms_total_median": float(np.median(total_ms)) if total_ms else 0.0,
        "ms_total_p95": float(np.percentile(total_ms, 95)) if total_ms else 0.0,
        "gyro_prior": gyro is not None,
    }
    return stream, summary


# ------------------------------------------------------------------------------------- folders


def _cam0_dir(path: Path) -> Path | None:
    for cand in (path / "mav0" / "cam0", path / "cam0", path):
        if (cand / "data.csv").is_file() and (cand / "data").is_dir():
            return cand
    return None


def _read_asl_list(cam0: Path) -> tuple[np.ndarray, list[Path]]:
    t_ns, files = [], []
    csv = cam0 / "data.csv"
    for line_no, line in enumerate(csv.read_text(errors="replace").splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        stamp, _, name = s.partition(",")
        try:
            t_ns.append(int(stamp.strip()))
        except ValueError as e:
            raise InputError(f"{csv}: line {line_no}: bad timestamp {stamp[:30]!r}") from e
        f = cam0 / "data" / name.strip()
        if not f.is_file():
            raise InputError(f"{csv}: line {line_no}: image {name.strip()!r} missing")
        files.append(f)
    return np.array(t_ns, np.int64), files


def _image_list(folder: Path) -> list[Path]:
    files = sorted(f for f in folder.iterdir() if f.suffix.lower() in _IMAGE_EXT)
    if not files:
        raise InputError(f"{folder}: no images (.png/.jpg) found")
    return files


def _resolve_camera(cam0: Path | None, folder: Path, camera: CameraModel | None,
                    intrinsics: str | Path | tuple | None, size: tuple[int, int]) -> CameraModel:
    from ..io.asl_yaml import read_camera_yaml
    from ..io.kitti import read_kitti_calib

    if camera is not None:
        return camera
    if isinstance(intrinsics, (tuple, list)):
        fx, fy, cx, cy = (float(v) for v in intrinsics[:4])
        return CameraModel(size[0], size[1], fx, fy, cx, cy, "radtan", tuple(float(v) for v in intrinsics[4:]) or (0.0,) * 4)
    if intrinsics is not None:
        p = Path(intrinsics)
        if p.suffix.lower() in (".yaml", ".yml"):
            return read_camera_yaml(p)[0]
        return read_kitti_calib(p, size[0], size[1])
    if cam0 is not None and (cam0 / "sensor.yaml").is_file():
        return read_camera_yaml(cam0 / "sensor.yaml")[0]
    for cand in (folder / "calib.txt", folder.parent / "calib.txt"):
        if cand.is_file():
            return read_kitti_calib(cand, size[0], size[1])
    raise InputError(f"{folder}: no camera given and no cam0/sensor.yaml or calib.txt found")


def _times_for(files: list[Path], folder: Path, times) -> np.ndarray:
    """Frame times [ns]: a times file (s per line) or array [s], a sibling times.txt, numeric ns stems."""
    from ..io.kitti import read_times

    if times is None:
        for cand in (folder / "times.txt", folder.parent / "times.txt"):
            if cand.is_file():
                times = cand
                break
    if times is not None:
        t_ns = read_times(times) if isinstance(times, (str, Path)) else np.round(np.asarray(times, float) * 1e9).astype(np.int64)
        if len(t_ns) < len(files):
            raise InputError(f"{times}: {len(t_ns)} times for {len(files)} images in {folder}")
        return t_ns[: len(files)]
    stems = [f.stem for f in files]
    if all(s.isdigit() for s in stems):
        return np.array([int(s) for s in stems], np.int64)
    raise InputError(f"{folder}: image names are not timestamps and no times file was given")


def frame_problem(path: Path, img: np.ndarray | None, size: tuple[int, int] | None) -> str | None:
    """Why a frame cannot be used, or None: not decodable, cut short (a JPEG without its end
    marker, a PNG without its IEND chunk: OpenCV decodes the part it has, grey below), or of
    another size than the first frame's."""
    if img is None:
        return "cannot be decoded"
    suffix = path.suffix.lower()
    if suffix in (".jpg", ".jpeg", ".png"):
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - 16))
            tail = f.read()
        if (suffix == ".png" and b"IEND" not in tail) or (suffix != ".png" and b"\xff\xd9" not in tail):
            return "truncated"
    if size is not None and (img.shape[1], img.shape[0]) != size:
        return f"{img.shape[1]}x{img.shape[0]} px, not the first frame's {size[0]}x{size[1]}"
    return None


def image_frames(files: list[Path], t_ns: np.ndarray, skipped: dict[str, list[str]] | None = None
                 ) -> Iterator[tuple[float, np.ndarray]]:
    """(t_s from the first image, grey frame) of image files with ns times; one decoded at a time.
    A frame that cannot be used (:func:`frame_problem`) is skipped and listed in ``skipped``
    (problem -> file names)."""
    import cv2  # in the function: OpenCV loads only when the VO runs
    size = None
    for t, f in zip(t_ns.tolist(), files):
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        problem = frame_problem(Path(f), img, size)
        if problem is not None:
            if skipped is not None:
                skipped.setdefault(problem, []).append(Path(f).name)
            continue
        size = size or (img.shape[1], img.shape[0])
        yield (t - int(t_ns[0])) * 1e-9, img


def _asl_gyro(cam0: Path | None, t0_ns: int) -> GyroPrior | None:
    """The rotation prior from the recording's ``imu0`` beside ``cam0`` (its ``T_BS`` extrinsics),
    on the clock of the first frame; None without one or when it cannot be read."""
    if cam0 is None or not (cam0.parent / "imu0" / "data.csv").is_file():
        return None
    from ..io.asl import read_asl
    try:
        ds = read_asl(cam0.parent, images=False)
    except InputError as e:
        log.warning("%s: no gyro prior for the VO (%s)", cam0.parent, e)
        return None
    if len(ds.imu) < 2:
        return None
    return GyroPrior(ds.imu.t_s + (ds.t0_ns - t0_ns) * 1e-9, ds.imu.gyro_rad_s, ds.calib.T_BC)


def tum_lines(stream: VoStream, t0_ns: int) -> str:
    """TUM text ``t x y z qx qy qz qw`` with t in absolute seconds (9 decimals)."""
    from ..io.trajectory import format_seconds

    out = ["# timestamp tx ty tz qx qy qz qw  (camera pose in V, VO units; segment in vo_summary.json)"]
    for t, p, q in zip(stream.t_s, stream.p_VC, stream.q_VC):
        t_ns = t0_ns + int(round(t * 1e9))
        vals = [float(v) for v in (p[0], p[1], p[2], q[1], q[2], q[3], q[0])]
        out.append(format_seconds(t_ns) + " " + " ".join(repr(v) for v in vals))
    return "\n".join(out) + "\n"


def run_vo_folder(input_path: str | Path, out_dir: str | Path, camera: CameraModel | None = None,
                  intrinsics: str | Path | tuple | None = None, times=None,
                  config: VoConfig | None = None, overwrite: bool = False) -> dict:
    """VO over an ASL folder's cam0 (data.csv + data/*) or a folder of images sorted by name.

    Writes ``out_dir/vo.tum`` and ``out_dir/vo_summary.json`` as one output folder
    (:func:`uavpose.io.output_folder.output_folder`); returns the summary.
    ``intrinsics``: a sensor.yaml, a KITTI calib.txt or (fx, fy, cx, cy[, k1, k2, p1, p2]).
    ``times``: a file of seconds per line or an array [s]; else cam0/data.csv, a times.txt beside the
    images or numeric (ns) file names.
    """
    import cv2  # in the function: OpenCV loads only when the VO runs
    folder = Path(input_path)
    inputs = (folder, times if isinstance(times, (str, Path)) else None,
              intrinsics if isinstance(intrinsics, (str, Path)) else None)
    check_output_path(out_dir, inputs, overwrite)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    cam0 = _cam0_dir(folder)
    if cam0 is not None and times is None:
        t_ns, files = _read_asl_list(cam0)
    else:
        files = _image_list(folder / "data" if (folder / "data").is_dir() and cam0 is not None else folder)
        t_ns = _times_for(files, folder, times)
    if len(files) == 0:
        raise InputError(f"{folder}: no frames")
    first = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
    if first is None:
        raise InputError(f"{files[0]}: cannot decode image")
    cam = _resolve_camera(cam0, folder, camera, intrinsics, (first.shape[1], first.shape[0]))
    skipped: dict[str, list[str]] = {}
    gyro = _asl_gyro(cam0, int(t_ns[0])) if camera is None and intrinsics is None else None
    stream, summary = run_vo(image_frames(files, t_ns, skipped), cam, config, gyro)
    if skipped:
        n = sum(len(v) for v in skipped.values())
        log.warning("%s: %d of %d frames skipped: %s", folder, n, len(files),
                    "; ".join(f"{len(v)} {k} ({', '.join(v[:3])}{', ...' if len(v) > 3 else ''})" for k, v in skipped.items()))
        summary["frames_skipped"] = {k: len(v) for k, v in skipped.items()}
    summary["segment_of_tracked"] = {str(s): int((stream.segment == s).sum()) for s in np.unique(stream.segment)}
    summary["input"] = str(folder)
    with output_folder(out_dir, inputs, overwrite) as out:
        atomic_write_text(out / "vo.tum", tum_lines(stream, int(t_ns[0])))
        atomic_write_text(out / "vo_summary.json", json.dumps(summary, indent=2) + "\n")
    return summary
