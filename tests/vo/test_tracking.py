"""Tracking on rendered sequences: accuracy, loss -> new segment, still frames, map bounds."""

import numpy as np
import pytest

from uavpose.geometry import so3_log
from uavpose.sim.render import default_camera, make_world, render_frame
from uavpose.vo import TrackingState, VisualOdometry, VoConfig, run_vo

from .vo_helpers import camera_path, umeyama

CAM = default_camera()


def _world(seed: int):
    return make_world(seed, n_boxes=25, box_area_m=14, box_height_m=(0.3, 1.5))


def _track(poses, world, config=None, seed=1):
    rng = np.random.default_rng(seed)
    vo = VisualOdometry(CAM, config)
    return vo, [vo.process(0.05 * i, render_frame(T, CAM, world, rng)) for i, T in enumerate(poses)]


def _per_frame_errors(poses, results):
    """Per-frame relative motion errors of the tracked frames after the Sim(3) scale alignment."""
    idx = [i for i, r in enumerate(results) if r.state == TrackingState.OK]
    P = np.array([results[i].T_VC[:3, 3] for i in idx])
    G = np.array([poses[i][:3, 3] for i in idx])
    s, _, _ = umeyama(P, G)
    dt, dr = [], []
    for a, b in zip(idx[:-1], idx[1:]):
        de = np.linalg.inv(results[a].T_VC) @ results[b].T_VC
        dg = np.linalg.inv(poses[a]) @ poses[b]
        dt.append(np.linalg.norm(s * de[:3, 3] - dg[:3, 3]))
        dr.append(np.degrees(np.linalg.norm(so3_log(de[:3, :3].T @ dg[:3, :3]))))
    return idx, np.array(dt), np.array(dr)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [3, 4])
def test_tracking_accuracy_on_rendered_flight(seed):
    poses = camera_path(100)
    _, results = _track(poses, _world(seed))
    idx, dt, dr = _per_frame_errors(poses, results)
    assert len(idx) >= 85 and all(results[i].state == TrackingState.OK for i in range(idx[0], 100))
    assert {r.segment for r in results if r.state == TrackingState.OK} == {0}
    # per frame (4 cm, ~0.4 deg of true motion): RMS within 1 cm and 0.1 deg, no frame off by 3 cm / 0.3 deg
    assert np.sqrt(np.mean(dt**2)) < 0.01 and np.sqrt(np.mean(dr**2)) < 0.1
    assert dt.max() < 0.03 and dr.max() < 0.3
    # the whole flight after Sim(3) alignment
    P = np.array([results[i].T_VC[:3, 3] for i in idx])
    G = np.array([poses[i][:3, 3] for i in idx])
    s, R, t = umeyama(P, G)
    assert np.linalg.norm(s * P @ R.T + t - G, axis=1).max() < 0.05


@pytest.mark.slow
def test_black_frames_force_a_new_segment():
    poses = camera_path(60)
    world = _world(4)
    rng = np.random.default_rng(2)
    vo = VisualOdometry(CAM)
    states, segments = [], []
    for i, T in enumerate(poses):
        img = np.zeros((CAM.height, CAM.width), np.uint8) if 25 <= i < 30 else render_frame(T, CAM, world, rng)
        r = vo.process(0.05 * i, img)
        states.append(r.state)
        segments.append(r.segment)
        if r.state == TrackingState.OK:
            assert r.T_VC is not None and r.n_tracked >= VoConfig().min_tracked
        else:
            assert r.T_VC is None
    assert TrackingState.LOST in states[25:30]
    first = [s for s, st in zip(segments[:25], states[:25]) if st == TrackingState.OK]
    after = [s for s, st in zip(segments[30:], states[30:]) if st == TrackingState.OK]
    assert first and set(first) == {0}
    assert after and set(after) == {1}


def test_still_frames_never_initialize():
    world = _world(4)
    T = camera_path(1)[0]
    rng = np.random.default_rng(3)
    stream, summary = run_vo(((0.05 * i, render_frame(T, CAM, world, rng)) for i in range(12)), CAM)
    assert len(stream) == 0 and summary["not_initialized"] == 12 and summary["segments"] == 0


@pytest.mark.slow
def test_map_bounds_hold():
    cfg = VoConfig(max_keyframes=5, max_map_points=600)
    vo, results = _track(camera_path(60), _world(3), cfg)
    assert sum(r.state == TrackingState.OK for r in results) >= 45
    assert len(vo.map.keyframes) <= 5 and vo.map.n_points <= 600
    assert sum(r.is_keyframe for r in results) > 5  # the bound was exercised


@pytest.mark.slow
def test_bad_input_warns_and_starts_a_new_segment(caplog):
    """A frame of another size and a gap of seconds: a warning naming the frame, no pose for the
    odd frame, and the next map is a new segment (never a crash, never a pose across the gap)."""
    poses = camera_path(50)
    world = _world(4)
    rng = np.random.default_rng(2)
    vo = VisualOdometry(CAM)
    out = []
    with caplog.at_level("WARNING", logger="uavpose.vo.tracking"):
        for i, T in enumerate(poses):
            t = 0.05 * i + (5.0 if i >= 35 else 0.0)  # 5 s without frames before frame 35
            img = render_frame(T, CAM, world, rng)
            if i == 20:
                img = img[:200, :300].copy()
            out.append(vo.process(t, img))
    assert out[20].state != TrackingState.OK and out[20].T_VC is None
    assert any("VO frame 20 " in m and "300x200 px" in m for m in caplog.messages)
    assert any("VO frame 35 " in m and "since the previous frame" in m for m in caplog.messages)
    segs = [r.segment for r in out if r.state == TrackingState.OK]
    before = {r.segment for r in out[:20] if r.state == TrackingState.OK}
    middle = {r.segment for r in out[21:35] if r.state == TrackingState.OK}
    after = {r.segment for r in out[35:] if r.state == TrackingState.OK}
    assert before == {0} and middle and min(middle) > 0 and after and min(after) > max(middle)
    assert segs == sorted(segs)
