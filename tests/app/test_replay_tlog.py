"""``uavpose replay-mavlink`` of a session's message log (a ``.tlog``): the frames and their receive
times read back, and a damaged frame costing only itself."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.app.replay_mavlink import FC, pack, tlog_packets
from uavpose.errors import InputError
from uavpose.io.mavlink import mavlink_module
from uavpose.io.mavlink_link import MessageLog


def _log(path, packets, t0=1_000.0, damage: int | None = None):
    log = MessageLog(path)
    for k, p in enumerate(packets):
        buf = bytearray(p.buf)
        if k == damage:
            buf[len(buf) // 2] ^= 0xFF  # a flipped payload byte: the frame's CRC fails
        log.write(bytes(buf), t0 + p.t_s)
    log.close()


@pytest.fixture()
def packets():
    mu = mavlink_module()
    return pack([(0.01 * k, FC, mu.MAVLink_heartbeat_message(6, 8, 0, k, 4, 3)) for k in range(20)])


def test_a_message_log_reads_back_frame_for_frame_with_its_times(tmp_path, packets):
    _log(tmp_path / "a.tlog", packets)
    back = tlog_packets(tmp_path / "a.tlog", vo_to=False)
    assert [p.buf for p in back] == [p.buf for p in packets]
    assert np.allclose([p.t_s for p in back], [p.t_s for p in packets], atol=2e-6)  # whole microseconds


def test_a_damaged_frame_costs_only_itself(tmp_path, packets):
    _log(tmp_path / "d.tlog", packets, damage=7)
    back = tlog_packets(tmp_path / "d.tlog", vo_to=False)
    assert [p.buf for p in back] == [p.buf for k, p in enumerate(packets) if k != 7]
    assert np.allclose([p.t_s for p in back], [p.t_s for k, p in enumerate(packets) if k != 7], atol=2e-6)


def test_a_file_of_no_frames_is_refused(tmp_path):
    (tmp_path / "e.tlog").write_bytes(b"\x00" * 64)
    with pytest.raises(InputError, match="e.tlog: no MAVLink message in it"):
        tlog_packets(tmp_path / "e.tlog", vo_to=False)
