"""Corrupted ROS bags and ULogs (hypothesis): nothing but the project's own error escapes."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from io_helpers import make_dataset
from io_ulog_writer import write_ulog
from test_io_ulog import _topics
from uavpose.errors import UavposeError
from uavpose.io.rosbag import read_bag
from uavpose.io.rosbag_write import write_bag
from uavpose.io.ulog import read_ulog

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def originals():
    d = Path(tempfile.mkdtemp(prefix="uavpose-corrupt-"))
    ds = make_dataset(seed=3, n_imu=300)
    bag1 = write_bag(ds, d / "r1.bag", version=1)
    bag2 = write_bag(ds, d / "r2", version=2, storage="sqlite3")
    ulg = d / "a.ulg"
    write_ulog(ulg, _topics(200)[0])
    yield {"bag1": Path(bag1), "bag2": Path(bag2), "ulog": ulg}
    shutil.rmtree(d, ignore_errors=True)


def _corrupt(data: bytes, flips: list[tuple[int, int]], cut: float) -> bytes:
    b = bytearray(data)
    for pos, val in flips:
        b[pos % len(b)] = val
    return bytes(b[: max(1, int(len(b) * cut))])


def _read_or_project_error(read, path: Path) -> None:
    try:
        read(path)
    except UavposeError:
        pass  # a one-line project error: the wanted outcome for a broken file


corruption = st.tuples(st.lists(st.tuples(st.integers(0, 10**7), st.integers(0, 255)), max_size=20), st.floats(0.05, 1.0))


@SETTINGS
@given(corruption)
def test_corrupted_ros1_bag(originals, c):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.bag"
        p.write_bytes(_corrupt(originals["bag1"].read_bytes(), *c))
        _read_or_project_error(read_bag, p)


@SETTINGS
@given(corruption)
def test_corrupted_ros2_bag(originals, c):
    with tempfile.TemporaryDirectory() as d:
        dst = Path(d) / "x"
        shutil.copytree(originals["bag2"], dst)
        db = next(dst.glob("*.db3"))
        db.write_bytes(_corrupt(db.read_bytes(), *c))
        _read_or_project_error(read_bag, dst)


@SETTINGS
@given(corruption)
def test_corrupted_ulog(originals, c):
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.ulg"
        p.write_bytes(_corrupt(originals["ulog"].read_bytes(), *c))
        _read_or_project_error(read_ulog, p)
