"""Fuzz of the recording readers (issue 20): the ASL folder (every CSV and yaml in it), ROS 1 and
ROS 2 bags and PX4 ULogs. One test body per reader, two tiers (fuzz_harness.TIERS)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fuzz_harness import BINARY_KINDS, TIERS, Reader, as_is, fuzz
from io_helpers import make_dataset
from io_ulog_writer import px4_topics, write_ulog
from uavpose.dataset import Dataset
from uavpose.io.asl import read_asl, write_asl
from uavpose.io.rosbag import read_bag
from uavpose.io.rosbag_write import write_bag
from uavpose.io.ulog import read_ulog

ASL_FILES = ("imu0/data.csv", "mag0/data.csv", "range0/data.csv", "vo0/data.csv", "cam0/data.csv",
             "state_groundtruth_estimate0/data.csv", "imu0/sensor.yaml", "cam0/sensor.yaml", "range0/sensor.yaml",
             "mag0/sensor.yaml", "body.yaml")


def check_dataset(ds: Dataset) -> None:
    """A returned dataset: every stream's counts add up and at least one row was used."""
    for name, r in ds.meta["read_report"].items():
        assert r["used"] + r["malformed"] + r["duplicate"] + r["backwards"] == r["rows"], (name, r)
        assert r["used"] >= 1, (name, r)
    assert len(ds.imu) >= 1


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz-rec")


@pytest.mark.parametrize("n", TIERS)
def test_fuzz_asl_folder(work, n):
    rec = work / "rec"
    if not rec.exists():
        write_asl(make_dataset(5, n_imu=120, frames=True), rec)
    files = as_is(*(rec / "mav0" / f for f in ASL_FILES))
    fuzz(Reader("asl folder", files, lambda: read_asl(rec), check_dataset, names=(str(rec),)), n)


@pytest.mark.parametrize("n", TIERS)
@pytest.mark.parametrize("version", [1, 2])
def test_fuzz_rosbag(work, version, n):
    bag = work / ("bag1.bag" if version == 1 else "bag2")
    if not bag.exists():  # the quick tier's, when it ran first in this process
        write_bag(make_dataset(seed=3, n_imu=80), bag, version=version, storage="sqlite3")
    files = as_is(bag) if version == 1 else as_is(*bag.glob("*.db3"), bag / "metadata.yaml")
    fuzz(Reader(f"ros{version} bag", files, lambda: read_bag(bag), check_dataset, names=(str(bag),),
                kinds=BINARY_KINDS), n)


@pytest.mark.parametrize("n", TIERS)
def test_fuzz_ulog(work, n):
    path = work / "a.ulg"
    write_ulog(path, px4_topics(200)[0])
    fuzz(Reader("ulog", as_is(path), lambda: read_ulog(path), check_dataset, names=(str(path),),
                kinds=BINARY_KINDS + ("non_utf8",)), n)

