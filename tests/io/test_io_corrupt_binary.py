"""Corrupted ROS bags and ULogs (hypothesis): nothing but the project's own error escapes."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from io_helpers import make_dataset
from io_ulog_writer import px4_topics, write_ulog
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
    write_ulog(ulg, px4_topics(200)[0])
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


def _victim(originals, kind: str, d: Path) -> tuple[Path, Path, object]:
    """(file to corrupt, path to read, reader) for one kind of binary recording."""
    if kind == "ros2":
        dst = d / "x"
        shutil.copytree(originals["bag2"], dst)
        return next(dst.glob("*.db3")), dst, read_bag
    if kind == "ros1":
        p = d / "x.bag"
        p.write_bytes(originals["bag1"].read_bytes())
        return p, p, read_bag
    p = d / "x.ulg"
    p.write_bytes(originals["ulog"].read_bytes())
    return p, p, read_ulog


@pytest.mark.parametrize("kind", ["ros1", "ros2", "ulog"])
@SETTINGS
@given(c=corruption)
def test_corrupted_binary_recording(originals, kind, c):
    with tempfile.TemporaryDirectory() as d:
        target, path, read = _victim(originals, kind, Path(d))
        target.write_bytes(_corrupt(target.read_bytes(), *c))
        _read_or_project_error(read, path)
