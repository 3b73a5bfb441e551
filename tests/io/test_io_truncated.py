"""Recordings cut short (issue 20 item 7): a ULog, a ROS 1 bag and a ROS 2 sqlite3 bag are read as
far as they parse, with a warning that says so and how much was read; nothing usable is an error."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from io_helpers import DATA, make_dataset
from io_ulog_writer import px4_topics, write_ulog
from uavpose.app.summary import damaged_file_warnings
from uavpose.errors import InputError
from uavpose.io.rosbag import read_bag
from uavpose.io.rosbag_write import write_bag
from uavpose.io.ulog import read_ulog

N_IMU = 200
FRACTIONS = (0.3, 0.55, 0.8, 0.97)


def _boundaries(data: bytes) -> set[int]:
    """Offsets where a ULog message ends (the oracle: the format's framing, walked here apart)."""
    out, pos = {16}, 16
    while pos + 3 <= len(data):
        pos += 3 + data[pos] + 256 * data[pos + 1]
        out.add(pos)
    return out


def test_ulog_cut_inside_a_message_is_read_in_part_with_a_warning(tmp_path, caplog):
    full = tmp_path / "full.ulg"
    write_ulog(full, px4_topics(N_IMU)[0])
    data = full.read_bytes()
    assert not read_ulog(full).meta["file_corrupt"]
    ends = _boundaries(data)
    counts = []
    for f in FRACTIONS:
        cut = int(len(data) * f)
        cut += 1 if cut in ends else 0  # a cut on a message boundary is a shorter, whole log
        p = tmp_path / f"cut_{f}.ulg"
        p.write_bytes(data[:cut])
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="uavpose.io.ulog"):
            ds = read_ulog(p)
        assert ds.meta["file_corrupt"] is True
        t = ds.meta["file_truncated"]
        assert t["bytes_total"] == cut and max(e for e in ends if e <= cut) == t["bytes_read"] < cut
        said = [r.getMessage() for r in caplog.records if "truncated ULog" in r.getMessage()]
        assert len(said) == 1 and f"{t['bytes_read']} of {cut} bytes parsed" in said[0], said
        assert f"{len(ds.imu)} IMU samples" in said[0]
        assert 0 < len(ds.imu) < N_IMU
        counts.append(len(ds.imu))
    assert counts == sorted(counts) and counts[-1] > counts[0]  # later cuts keep more


def test_ulog_cut_in_its_definitions_is_an_error(tmp_path):
    p = tmp_path / "a.ulg"
    write_ulog(p, px4_topics(N_IMU)[0])
    p.write_bytes(p.read_bytes()[:120])
    with pytest.raises(InputError, match="a.ulg"):
        read_ulog(p)


def _cut_bag(tmp_path: Path, version: int, f: float) -> tuple[Path, int, int]:
    """A bag of make_dataset cut at fraction ``f`` of its data file: (path, cut size, full size)."""
    src = tmp_path / ("full.bag" if version == 1 else "full")
    if not src.exists():
        write_bag(make_dataset(3, n_imu=N_IMU), src, version=version, storage="sqlite3")
    dst = tmp_path / (f"cut_{f}.bag" if version == 1 else f"cut_{f}")
    if version == 1:
        data = src.read_bytes()
        dst.write_bytes(data[: int(len(data) * f)])
        return dst, int(len(data) * f), len(data)
    shutil.copytree(src, dst)
    db = next(dst.glob("*.db3"))
    data = db.read_bytes()
    db.write_bytes(data[: int(len(data) * f)])
    return dst, int(len(data) * f), len(data)


@pytest.mark.parametrize("version", [1, 2])
def test_bag_cut_short_is_read_in_part_with_a_warning(tmp_path, caplog, version):
    imu = []
    for f in FRACTIONS[1:]:
        path, cut, size = _cut_bag(tmp_path, version, f)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="uavpose.io.rosbag"):
            ds = read_bag(path)
        t = ds.meta["file_truncated"]
        assert ds.meta["file_corrupt"] is True
        said = [r.getMessage() for r in caplog.records if "truncated or corrupt bag" in r.getMessage()]
        assert len(said) == 1, said
        if version == 1:
            assert t["bytes_total"] == cut and 0 < t["bytes_read"] <= cut
            assert f"{t['bytes_read']} of {cut} bytes parsed" in said[0]
        else:
            assert t["bytes_read"] == cut and t["bytes_total"] == size
        assert f"imu {len(ds.imu)}" in said[0]
        assert 0 < len(ds.imu) <= N_IMU and (f > 0.9 or len(ds.imu) < N_IMU)  # the last 3 %: the index
        assert np.all(np.diff(ds.imu.t_s) > 0)
        assert damaged_file_warnings(ds) == [f"{path}: truncated or corrupt file ({t['reason']}; {t['bytes_read']} of "
                                             f"{t['bytes_total']} bytes parsed), only what parsed was used"]
        imu.append(len(ds.imu))
    assert imu == sorted(imu) and imu[-1] > imu[0]


@pytest.mark.parametrize("version", [1, 2])
def test_bag_cut_before_any_message_is_an_error(tmp_path, version):
    path, _, _ = _cut_bag(tmp_path, version, 0.02)
    with pytest.raises(InputError, match="not a readable ROS bag"):
        read_bag(path)


REAL_ULOG = DATA / "px4_ulog" / "ecl_log008.ulg"


@pytest.mark.data
@pytest.mark.skipif(not REAL_ULOG.is_file(), reason=f"real log {REAL_ULOG} absent")
def test_real_ulog_cut_is_read_in_part_with_a_warning(tmp_path, caplog):
    """The issue's case: a PX4 log cut short was read in part with no word (14,579 IMU samples whole)."""
    data = REAL_ULOG.read_bytes()
    whole = read_ulog(REAL_ULOG)
    assert "file_truncated" not in whole.meta  # a whole log ends on a message boundary
    p = tmp_path / "cut.ulg"
    p.write_bytes(data[: int(len(data) * 0.4) + 1])
    with caplog.at_level(logging.WARNING, logger="uavpose.io.ulog"):
        ds = read_ulog(p)
    t = ds.meta["file_truncated"]
    assert t["bytes_total"] == int(len(data) * 0.4) + 1 > t["bytes_read"] > t["bytes_total"] - 65536
    assert 0 < len(ds.imu) < len(whole.imu)
    assert any(f"truncated ULog: {t['bytes_read']} of {t['bytes_total']} bytes parsed" in r.getMessage()
               and f"{len(ds.imu)} IMU samples" in r.getMessage() for r in caplog.records)
