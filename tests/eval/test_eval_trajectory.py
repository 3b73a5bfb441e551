"""eval.trajectory: validation, immutability, TUM round trip, io trajectories with epochs."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import synthetic_trajectory

from uavpose.errors import InputError
from uavpose.eval.association import associate
from uavpose.eval.trajectory import as_trajectory, format_tum, load_trajectory, path_lengths, read_tum
from uavpose.io.trajectory import Trajectory


def test_arrays_are_private_read_only_copies():
    t, p, q = np.arange(3.0), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1))
    traj = Trajectory(t, p, q)
    p[0, 0] = 5.0
    assert traj.p[0, 0] == 0.0
    with pytest.raises(ValueError):
        traj.p[0, 0] = 1.0


@pytest.mark.parametrize(
    "t,q,match",
    [
        ([0.0, 2.0, 1.0], [[1, 0, 0, 0]] * 3, "backwards at row 2"),
        ([0.0, 1.0, 2.0], [[1, 0, 0, 0], [2, 0, 0, 0], [1, 0, 0, 0]], "unit quaternion at row 1"),
        ([0.0, np.nan, 2.0], [[1, 0, 0, 0]] * 3, "non-finite value at row 1"),
    ],
)
def test_bad_input_names_the_row(t, q, match):
    with pytest.raises(InputError, match=match):
        Trajectory(np.array(t), np.zeros((3, 3)), np.array(q, dtype=float))


def test_tum_round_trip(tmp_path):
    traj = synthetic_trajectory(n=20, seed=3)
    path = tmp_path / "a.tum"
    path.write_text(format_tum(traj))
    back = read_tum(path)
    np.testing.assert_allclose(back.p, traj.p, atol=1e-9)
    np.testing.assert_allclose(back.q_wxyz, traj.q_wxyz, atol=1e-9)
    via_io = load_trajectory(path)
    np.testing.assert_allclose(via_io.t_s, traj.t_s, atol=1e-6)


def test_io_trajectories_on_one_clock_associate_across_epochs():
    t_ns = 1_403_715_273_262_142_976 + np.arange(50) * 5_000_000
    q = np.tile([1.0, 0, 0, 0], (50, 1))
    a = Trajectory((t_ns - t_ns[0]) / 1e9, np.zeros((50, 3)), q, int(t_ns[0]))
    b = Trajectory((t_ns[10:] - t_ns[10]) / 1e9, np.zeros((40, 3)), q[10:], int(t_ns[10]))
    i_a, i_b = associate(as_trajectory(a).t_s, as_trajectory(b).t_s, max_gap_s=1e-4)
    np.testing.assert_array_equal(i_a, np.arange(10, 50))
    np.testing.assert_array_equal(i_b, np.arange(40))


def test_path_lengths():
    np.testing.assert_allclose(path_lengths(np.array([[0, 0, 0], [3, 4, 0], [3, 4, 1.0]])), [0, 5, 6])
