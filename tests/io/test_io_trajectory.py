"""Trajectory formats: detection, read -> write -> read, evo reads our TUM, real files."""

from __future__ import annotations

import numpy as np
import pytest

from io_helpers import DATA, random_quats
from uavpose.errors import InputError
from uavpose.io.trajectory import (Trajectory, detect_format, read_trajectory, write_euroc_gt, write_kitti,
                                   write_orbslam3, write_trajectory, write_tum)


def _traj(seed: int = 0, n: int = 50, full: bool = False) -> Trajectory:
    rng = np.random.default_rng(seed)
    t_ns = 1403715273262142976 + np.cumsum(rng.integers(1, 10_000_000, n))
    t0 = int(t_ns[0])
    extra = {}
    if full:
        extra = {"v": rng.normal(size=(n, 3)), "b_g": rng.normal(0, 1e-3, (n, 3)), "b_a": rng.normal(0, 1e-2, (n, 3))}
    return Trajectory((t_ns - t0) * 1e-9, rng.normal(0, 5, (n, 3)), random_quats(rng, n), t0, **extra)


def _same(a: Trajectory, b: Trajectory, sign_free: bool = False, tol: float = 0.0) -> None:
    np.testing.assert_array_equal(a.t_ns(), b.t_ns())
    np.testing.assert_allclose(b.p, a.p, rtol=0, atol=tol)
    qa, qb = a.q_wxyz, b.q_wxyz
    if sign_free:
        qb = qb * np.sign(np.sum(qa * qb, axis=1))[:, None]
    np.testing.assert_allclose(qb, qa, rtol=0, atol=max(tol, 1e-15))


class TestRules:
    def test_repeated_stamp_is_refused(self):
        q = np.tile([1.0, 0, 0, 0], (3, 1))
        with pytest.raises(InputError, match="repeated stamp at row 2"):
            Trajectory(np.array([0.0, 1.0, 1.0]), np.zeros((3, 3)), q)

    def test_every_array_is_a_read_only_copy(self):
        a = _traj(9, n=5, full=True)
        v = np.array(a.v)
        b = Trajectory(a.t_s, a.p, a.q_wxyz, a.t0_ns, v=v, b_g=a.b_g, b_a=a.b_a)
        v[0, 0] = 99.0
        assert b.v[0, 0] != 99.0
        for name in ("t_s", "p", "q_wxyz", "v", "b_g", "b_a"):
            assert not getattr(b, name).flags.writeable, name

    def test_clocked_keeps_quaternion_bits_clockless_renormalises(self):
        a = _traj(10, n=200)
        q = a.q_wxyz * (1.0 + 1e-15)
        np.testing.assert_array_equal(Trajectory(a.t_s, a.p, q, a.t0_ns).q_wxyz, q)
        np.testing.assert_array_equal(Trajectory(a.t_s, a.p, q).q_wxyz, q / np.linalg.norm(q, axis=1)[:, None])

    def test_subset_keeps_clock_and_extras(self):
        a = _traj(11, n=20, full=True)
        b = a.subset(slice(5, 10))
        assert b.t0_ns == a.t0_ns and len(b) == 5
        np.testing.assert_array_equal(b.t_ns(), a.t_ns()[5:10])
        np.testing.assert_array_equal(b.b_a, a.b_a[5:10])


class TestRoundTrip:
    @pytest.mark.parametrize("fmt", ["tum", "orbslam3", "euroc_gt"])
    def test_write_read_write_read(self, tmp_path, fmt):
        a = _traj(1, full=fmt == "euroc_gt")
        write_trajectory(a, tmp_path / "a.txt", fmt)
        b = read_trajectory(tmp_path / "a.txt", fmt=fmt)
        _same(a, b)
        write_trajectory(b, tmp_path / "b.txt", fmt)
        assert (tmp_path / "a.txt").read_text() == (tmp_path / "b.txt").read_text()
        if fmt == "euroc_gt":
            np.testing.assert_array_equal(a.v, b.v)
            np.testing.assert_array_equal(a.b_a, b.b_a)

    def test_kitti_with_times(self, tmp_path):
        a = _traj(2)
        write_kitti(a, tmp_path / "poses.txt", times_path=tmp_path / "times.txt")
        b = read_trajectory(tmp_path / "poses.txt")  # finds times.txt beside it
        _same(a, b, sign_free=True, tol=1e-12)

    def test_kitti_without_times_uses_frame_index(self, tmp_path):
        a = _traj(3, n=5)
        write_kitti(a, tmp_path / "00.txt")
        b = read_trajectory(tmp_path / "00.txt", fmt="kitti")
        assert b.t0_ns is None
        np.testing.assert_array_equal(b.t_s, np.arange(5.0))

    def test_epoch_change(self, tmp_path):
        a = _traj(4)
        write_tum(a, tmp_path / "a.tum")
        b = read_trajectory(tmp_path / "a.tum", t0_ns=a.t0_ns - 2_000_000_000)
        np.testing.assert_allclose(b.t_s, a.t_s + 2.0, atol=1e-12)
        np.testing.assert_array_equal(b.with_epoch(a.t0_ns).t_ns(), a.t_ns())


class TestDetection:
    def test_rules(self, tmp_path):
        a = _traj(5)
        for fmt, name in [("tum", "x.txt"), ("orbslam3", "y.txt"), ("euroc_gt", "z.csv"), ("kitti", "k.txt")]:
            write_trajectory(a, tmp_path / name, fmt)
            assert detect_format(tmp_path / name) == fmt
        (tmp_path / "w.txt").write_text("1 2 3\n")
        with pytest.raises(InputError, match=r"w\.txt: line 1: cannot tell"):
            detect_format(tmp_path / "w.txt")

    def test_forcing_overrides(self, tmp_path):
        a = _traj(6)
        write_orbslam3(a, tmp_path / "o.txt")
        with pytest.raises(InputError, match="bad timestamp"):  # ns forced as seconds: out of range
            read_trajectory(tmp_path / "o.txt", fmt="tum")
        b = read_trajectory(tmp_path / "o.txt", fmt="orbslam3")
        np.testing.assert_array_equal(b.t_ns(), a.t_ns())
        with pytest.raises(InputError, match="expected 12 fields"):
            read_trajectory(tmp_path / "o.txt", fmt="kitti")
        with pytest.raises(InputError, match="unknown trajectory format"):
            read_trajectory(tmp_path / "o.txt", fmt="bogus")


def test_evo_reads_our_tum(tmp_path):
    from evo.tools import file_interface

    a = _traj(7)
    write_tum(a, tmp_path / "a.tum")
    e = file_interface.read_tum_trajectory_file(str(tmp_path / "a.tum"))
    np.testing.assert_allclose(e.timestamps, a.t_ns() * 1e-9, rtol=0, atol=1e-6)
    np.testing.assert_allclose(e.positions_xyz, a.p, atol=1e-12)
    np.testing.assert_allclose(e.orientations_quat_wxyz, a.q_wxyz, atol=1e-12)


def test_bad_rows_counted(tmp_path):
    a = _traj(8, n=300)
    write_tum(a, tmp_path / "a.tum")
    lines = (tmp_path / "a.tum").read_text().splitlines()
    lines[10] = lines[10].rsplit(" ", 1)[0] + " 5.0"  # non-unit quaternion
    (tmp_path / "a.tum").write_text("\n".join(lines) + "\n")
    b = read_trajectory(tmp_path / "a.tum")
    assert b.report["malformed"] == 1 and b.report["used"] == 299 and "line 11" in b.report["first_problem"]


needs_data = pytest.mark.skipif(not (DATA / "euroc_V1_01").is_dir(), reason=f"real data folder {DATA} absent")


@pytest.mark.data
@needs_data
class TestRealFiles:
    def test_orbslam2_stereo_peer(self):
        t = read_trajectory(DATA / "euroc_V1_01/peers/orbslam2_stereo.tum")
        assert len(t) == 2839 and t.t0_ns == 1403715273262143000
        np.testing.assert_array_equal(t.q_wxyz[0], [1, 0, 0, 0])
        assert t.t_s[-1] == pytest.approx(1403715418.812 - 1403715273.262143, abs=1e-3)

    def test_all_peers_read(self):
        for p in sorted((DATA / "euroc_V1_01/peers").iterdir()):
            t = read_trajectory(p)
            assert len(t) > 100 and t.report["malformed"] == t.report["backwards"] == 0, p.name
            assert t.report["rows"] == sum(1 for ln in p.read_text().splitlines() if ln.strip() and ln[0] != "#")
        ice = read_trajectory(DATA / "euroc_V1_01/peers/iceba_mono_imu.tum")  # repeats 5 stamps
        assert ice.report["duplicate"] == 5 and len(ice) == 2656

    def test_openvins_ground_truths(self):
        gt = read_trajectory(DATA / "euroc_V1_01/groundtruth_alternatives/openvins_vicon2gt_V1_01_easy.csv")
        assert len(gt) == 2895 and gt.t0_ns == 1403715273262142976 and gt.v is not None
        assert gt.b_g[0, 2] == pytest.approx(0.0770299)
        tum = read_trajectory(DATA / "euroc_V1_01/groundtruth_alternatives/openvins_V1_01_easy_original_tum.txt")
        assert len(tum) == 28712 and tum.t0_ns == 1403715274302140000
        np.testing.assert_allclose(tum.q_wxyz[0], [0.060514, -0.828459, -0.058956, -0.553641], atol=1e-5)
        mh = read_trajectory(DATA / "euroc_MH_01/groundtruth_alternatives/openvins_MH_01_easy_original_tum_stretch.txt")
        assert len(mh) == 3190

    def test_kitti_poses_and_times(self):
        t = read_trajectory(DATA / "kitti_00/poses/00.txt")
        assert len(t) == 200 and t.t0_ns == 0
        assert t.t_s[-1] == pytest.approx(20.63096)
        np.testing.assert_allclose(t.p[-1], [52.96, -5.20, 89.59], atol=0.01)

    def test_evo_agrees_on_kitti(self):
        from evo.tools import file_interface

        ours = read_trajectory(DATA / "kitti_00/poses/00.txt")
        theirs = file_interface.read_kitti_poses_file(str(DATA / "kitti_00/poses/00.txt"))
        np.testing.assert_allclose(ours.p, theirs.positions_xyz, atol=1e-12)
        q = theirs.orientations_quat_wxyz * np.sign(np.sum(theirs.orientations_quat_wxyz * ours.q_wxyz, 1))[:, None]
        np.testing.assert_allclose(ours.q_wxyz, q, atol=1e-6)


@pytest.mark.data
@pytest.mark.skipif(not (DATA / "kitti_00").is_dir(), reason=f"real data folder {DATA / 'kitti_00'} absent")
def test_kitti_calib():
    from uavpose.io.kitti import read_kitti_calib

    cam = read_kitti_calib(DATA / "kitti_00/calib.txt", 1241, 376)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (718.856, 718.856, 607.1928, 185.2157)
    with pytest.raises(InputError, match="no line 'P9'"):
        read_kitti_calib(DATA / "kitti_00/calib.txt", 1241, 376, camera="P9")
