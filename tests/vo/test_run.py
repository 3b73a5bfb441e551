"""run_vo_folder: ASL cam0 folders and plain image folders -> vo.tum + vo_summary.json."""

import json

import cv2
import numpy as np
import pytest

from uavpose.errors import InputError
from uavpose.sim.render import default_camera, make_world, render_frame
from uavpose.vo import run_vo_folder

from .vo_helpers import camera_path

CAM = default_camera()
T0_NS = 1_403_636_584_763_555_584


def _frames(n=30):
    world = make_world(4, n_boxes=25, box_area_m=14, box_height_m=(0.3, 1.5))
    rng = np.random.default_rng(0)
    return [render_frame(T, CAM, world, rng) for T in camera_path(n)]


def _write_asl(root, frames, ext=".png"):
    cam0 = root / "mav0" / "cam0"
    (cam0 / "data").mkdir(parents=True)
    rows = ["#timestamp [ns],filename"]
    for i, img in enumerate(frames):
        t = T0_NS + i * 50_000_000
        cv2.imwrite(str(cam0 / "data" / f"{t}{ext}"), img)
        rows.append(f"{t},{t}{ext}")
    (cam0 / "data.csv").write_text("\r\n".join(rows) + "\r\n")
    (cam0 / "sensor.yaml").write_text(
        "sensor_type: camera\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]\n"
        f"rate_hz: 20\nresolution: [{CAM.width}, {CAM.height}]\ncamera_model: pinhole\n"
        f"intrinsics: [{CAM.fx}, {CAM.fy}, {CAM.cx}, {CAM.cy}]\ndistortion_model: radial-tangential\n"
        "distortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n")
    return root


@pytest.fixture(scope="module")
def frames():
    return _frames()


def test_asl_folder(tmp_path, frames):
    root = _write_asl(tmp_path / "seq", frames, ".jpg")
    summary = run_vo_folder(root, tmp_path / "out")
    assert summary["frames_read"] == 30 and summary["tracked"] >= 20 and summary["segments"] == 1
    rows = np.loadtxt(tmp_path / "out" / "vo.tum")
    assert rows.shape == (summary["tracked"], 8)
    assert np.allclose(np.linalg.norm(rows[:, 4:], axis=1), 1.0)
    # absolute seconds of the EuRoC clock, on the frame grid
    k = (rows[:, 0] - T0_NS * 1e-9) / 0.05
    assert np.abs(k - np.round(k)).max() < 1e-3
    on_disk = json.loads((tmp_path / "out" / "vo_summary.json").read_text())
    assert on_disk["tracked"] == summary["tracked"] and "extract" in on_disk["ms_per_frame_median"]
    assert not list((tmp_path / "out").glob(".*.tmp"))


@pytest.mark.slow
def test_image_folder_with_times_and_intrinsics(tmp_path, frames):
    folder = tmp_path / "images"
    folder.mkdir()
    for i, img in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:06d}.png"), img)
    (tmp_path / "times.txt").write_text("".join(f"{0.05 * i:.6e}\n" for i in range(len(frames))))
    summary = run_vo_folder(folder, tmp_path / "out", intrinsics=(CAM.fx, CAM.fy, CAM.cx, CAM.cy))
    rows = np.loadtxt(tmp_path / "out" / "vo.tum")
    assert summary["tracked"] == len(rows) >= 20
    k = rows[:, 0] / 0.05  # times from times.txt (seconds from frame 0)
    assert np.abs(k - np.round(k)).max() < 1e-3


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        run_vo_folder(tmp_path / "missing", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no images"):
        run_vo_folder(tmp_path / "empty", tmp_path / "out")
    (tmp_path / "noname").mkdir()
    cv2.imwrite(str(tmp_path / "noname" / "a.png"), np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="not timestamps"):
        run_vo_folder(tmp_path / "noname", tmp_path / "out", intrinsics=(1, 1, 5, 5))


def test_truncated_and_odd_sized_frames_are_skipped_and_named(tmp_path, frames, caplog):
    root = _write_asl(tmp_path / "seq", frames[:12], ".jpg")
    data = root / "mav0/cam0/data"
    names = sorted(p.name for p in data.iterdir())
    cut = data / names[5]
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])  # a truncated JPEG
    cv2.imwrite(str(data / names[8]), cv2.resize(frames[8], (320, 240)))  # another size
    with caplog.at_level("WARNING"):
        summary = run_vo_folder(root, tmp_path / "out")
    assert summary["frames_read"] == 10
    assert summary["frames_skipped"] == {"truncated": 1, f"320x240 px, not the first frame's {CAM.width}x{CAM.height}": 1}
    assert "2 of 12 frames skipped" in caplog.text and names[5] in caplog.text and names[8] in caplog.text


def test_frame_problem_on_whole_frames_is_none(tmp_path, frames):
    from uavpose.vo.run import frame_problem

    for ext in (".png", ".jpg"):
        p = tmp_path / f"f{ext}"
        cv2.imwrite(str(p), frames[0])
        assert frame_problem(p, cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), (CAM.width, CAM.height)) is None
    assert frame_problem(tmp_path / "f.png", None, None) == "cannot be decoded"
