"""``uavpose replay-mavlink``: a recording played as an autopilot (and a VO process) would send it
over MAVLink, at real time or faster, with optional loss, duplication and reordering
(docs/design.md section 15.4).

A recording (anything ``uavpose run`` reads, or a simulated scenario) becomes ``HIGHRES_IMU`` (the
magnetometer in the same message when its stamp is an IMU stamp, else its own), ``DISTANCE_SENSOR``,
``ATTITUDE`` from the truth when there is one (a reference), a 1 Hz ``HEARTBEAT``; the VO poses go
as ``ODOMETRY`` (:func:`uavpose.io.mavlink.vo_odometry_message`) at their arrival time (image time
plus the VO's latency) to ``--vo-to``, or on the same link. A ``.tlog`` (``uavpose live``'s message
log) is played as it was received. Sequence numbers are given before loss and reordering, so a
receiver can count both. What comes back (``uavpose live``'s ODOMETRY) is written to ``--record``
(a ``.tlog``); a ``TIMESYNC`` request is answered with the recording's clock.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..dataset import Dataset
from ..errors import InputError
from ..io.mavlink import (COMP_ID_VIO, attitude_message, distance_sensor_message, highres_imu_message, mavlink_module,
                          mavutil, usec, vo_odometry_message)
from ..io.mavlink_link import MessageLog, open_connection

FC, VO = "fc", "vo"


@dataclass(frozen=True)
class Packet:
    t_s: float  # send time, recording clock [s]
    channel: str
    buf: bytes
    kind: str


@dataclass
class ReplayStats:
    sent: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    received: int = 0
    timesync_answered: int = 0
    by_kind: dict = field(default_factory=dict)


def _packer(system: int, component: int):
    mav = mavlink_module().MAVLink(None, srcSystem=system, srcComponent=component)
    return mav


def flight_messages(ds: Dataset, attitude_hz: float = 50.0, vo_channel: str = VO) -> list[tuple[float, str, object]]:
    """``(t_send_s, channel, message)`` of a recording, in send order (ties: IMU first)."""
    mav = _packer(1, 1)
    out: list[tuple[float, int, str, object]] = []
    imu = ds.imu
    mag_at = {}
    if ds.mag is not None:
        mag_at = {usec(t): i for i, t in enumerate(ds.mag.t_s.tolist())}
    for k, t in enumerate(imu.t_s.tolist()):
        i = mag_at.pop(usec(t), None)
        out.append((t, 0, FC, highres_imu_message(mav, t, imu.gyro_rad_s[k], imu.acc_m_s2[k],
                                                   None if i is None else ds.mag.field_B[i])))
    for i in mag_at.values():
        out.append((float(ds.mag.t_s[i]), 3, FC, highres_imu_message(mav, float(ds.mag.t_s[i]), field_B_uT=ds.mag.field_B[i])))
    if ds.range is not None:
        for t, r in zip(ds.range.t_s.tolist(), ds.range.range_m.tolist()):
            out.append((t, 1, FC, distance_sensor_message(mav, t, r, ds.calib.range_min_m, ds.calib.range_max_m)))
    if ds.vo is not None:
        v = ds.vo
        arrival = v.t_arrival_s if v.t_arrival_s is not None else v.t_s
        seg = v.segment if v.segment is not None else np.zeros(len(v), int)
        for k in range(len(v)):
            out.append((float(arrival[k]), 2, vo_channel, vo_odometry_message(mav, float(v.t_s[k]), v.p_VC[k], v.q_VC[k],
                                                                                int(seg[k]))))
    if ds.truth is not None and attitude_hz > 0:
        step = max(int(round(1.0 / (attitude_hz * np.median(np.diff(ds.truth.t_s))))), 1) if len(ds.truth) > 1 else 1
        for k in range(0, len(ds.truth), step):
            t = float(ds.truth.t_s[k])
            out.append((t, 4, FC, attitude_message(mav, t, ds.truth.q_WB[k])))
    t0, t1 = float(imu.t_s[0]), float(imu.t_s[-1])
    beats = sorted(set(np.arange(np.ceil(t0), t1, 1.0).tolist() + [t1]))
    for ch in {FC, vo_channel} if ds.vo is not None else {FC}:  # the last one shows a receiver the losses before it
        out += [(t, 5, ch, mav.heartbeat_encode(2, 12, 0, 0, 4)) for t in beats]  # quadrotor, PX4, active
    out.sort(key=lambda x: (x[0], x[1]))
    return [(t, ch, m) for t, _, ch, m in out]


def pack(messages: list[tuple[float, str, object]]) -> list[Packet]:
    """Bytes with each channel's own sequence numbers (FC: system 1 component 1; VO: 1/197)."""
    packers = {FC: _packer(1, 1), VO: _packer(1, COMP_ID_VIO)}
    out = []
    for t, ch, msg in messages:
        mav = packers[ch]
        out.append(Packet(t, ch, bytes(msg.pack(mav)), msg.get_type()))
        mav.seq = (mav.seq + 1) % 256
    return out


def tlog_packets(path: Path, vo_to: bool) -> list[Packet]:
    """The frames of a ``.tlog`` with their receive times (seconds since the first), read by
    pymavlink's log reader (which finds the next stamp again after a damaged frame)."""
    conn = mavutil().mavlink_connection(str(path), robust_parsing=True)
    out, t_first = [], None
    try:
        while (m := conn.recv_msg()) is not None:
            if m.get_type() == "BAD_DATA":
                continue
            t = conn.timestamp  # the message's receive stamp [s]
            t_first = t if t_first is None else t_first
            ch = VO if vo_to and m.get_srcComponent() == COMP_ID_VIO else FC
            out.append(Packet(t - t_first, ch, bytes(m.get_msgbuf()), m.get_type()))
    finally:
        conn.close()
    if not out:
        raise InputError(f"{path}: no MAVLink message in it")
    return out


def impair(packets: list[Packet], loss: float, duplicate: float, reorder: float, seed: int,
           stats: ReplayStats) -> list[Packet]:
    """Drop (not heartbeats), duplicate and delay (2-20 ms) packets at the given fractions."""
    rng = np.random.default_rng(seed)
    out = []
    for p in packets:
        if p.kind != "HEARTBEAT" and rng.random() < loss:
            stats.dropped += 1
            continue
        if rng.random() < reorder:
            p = Packet(p.t_s + rng.uniform(0.002, 0.02), p.channel, p.buf, p.kind)
            stats.reordered += 1
        out.append(p)
        if rng.random() < duplicate:
            out.append(p)
            stats.duplicated += 1
    out.sort(key=lambda p: p.t_s)
    return out


def play(packets: list[Packet], to: str, vo_to: str | None, speed: float, record: Path | None,
         stats: ReplayStats, clock_offset_s: float = 0.0, linger_s: float = 0.5) -> ReplayStats:
    """Send ``packets`` at ``speed`` times real time; answer TIMESYNC; record what comes back (after
    the last packet, until nothing has come for ``linger_s``)."""
    conns = {FC: open_connection(to, "--to", 1, 2, input=False)}  # its own replies (TIMESYNC) as component 2: a sequence apart
    conns[VO] = open_connection(vo_to, "--vo-to", 1, COMP_ID_VIO, input=False) if vo_to else conns[FC]
    log = MessageLog(record) if record is not None else None
    t_first = packets[0].t_s
    wall0 = time.perf_counter()
    try:
        for p in packets:
            due = wall0 + (p.t_s - t_first) / speed
            while (now := time.perf_counter()) < due:
                _receive(conns[FC], log, stats, t_first + (now - wall0) * speed + clock_offset_s)
                time.sleep(min(due - now, 0.001))
            conns[p.channel].write(p.buf)
            stats.sent += 1
            stats.by_kind[p.kind] = stats.by_kind.get(p.kind, 0) + 1
        quiet_until = time.perf_counter() + linger_s
        while time.perf_counter() < quiet_until:  # what comes back after the last packet, until linger_s of silence
            if _receive(conns[FC], log, stats, None):
                quiet_until = time.perf_counter() + linger_s
            time.sleep(0.005)
    finally:
        if log is not None:
            log.close()
        for c in {id(c): c for c in conns.values()}.values():
            c.close()
    return stats


def _receive(conn, log: MessageLog | None, stats: ReplayStats, clock_s: float | None) -> int:
    n = 0  # the poses among them (heartbeats do not keep a linger going)
    while (m := conn.recv_msg()) is not None:
        n += m.get_type() in ("ODOMETRY", "VISION_POSITION_ESTIMATE")
        if m.get_type() == "BAD_DATA":
            continue
        stats.received += 1
        if log is not None:
            log.write(m.get_msgbuf())
        if m.get_type() == "TIMESYNC" and m.tc1 == 0 and clock_s is not None:
            conn.mav.timesync_send(int(clock_s * 1e9), m.ts1)
            stats.timesync_answered += 1
    if log is not None:
        log.flush()
    return n




def with_vo_loss(ds: Dataset, t0_s: float, t1_s: float) -> Dataset:
    """``ds`` with no VO pose in ``[t0_s, t1_s)`` and the poses after it a new map segment, expressed
    in a new V (the camera at the segment's first pose), as a VO that lost tracking and started again."""
    import dataclasses

    from ..dataset import VoStream
    from ..geometry import quat_conj, quat_to_rot, quats_mul

    v = ds.vo
    if v is None:
        raise InputError("--vo-loss: the recording has no VO")
    keep = (v.t_s < t0_s) | (v.t_s >= t1_s)
    after = v.t_s[keep] >= t1_s
    p, q = v.p_VC[keep].copy(), v.q_VC[keep].copy()
    seg = (v.segment[keep] if v.segment is not None else np.zeros(int(keep.sum()), int)).copy()
    if after.any():
        i = int(np.argmax(after))
        R0, p0, q0 = quat_to_rot(q[i]), p[i].copy(), q[i].copy()
        p[after] = (p[after] - p0) @ R0
        q[after] = quats_mul(np.broadcast_to(quat_conj(q0), q[after].shape), q[after])
        seg[after] += 1
    arr = v.t_arrival_s[keep] if v.t_arrival_s is not None else None
    return dataclasses.replace(ds, vo=VoStream(v.t_s[keep], p, q, seg, arr))


def load_recording(recording: str, calib: str | None = None) -> Dataset | list[Packet]:
    """``sim:SCENARIO[:SEED]`` simulated, a ``.tlog`` as packets, else a recording ``uavpose run`` reads."""
    if recording.startswith("sim:"):
        from ..sim import scenarios

        _, scenario, *rest = recording.split(":")
        if len(rest) > 1 or (rest and not rest[0].isdigit()):
            raise InputError(f"{recording!r}: expected sim:SCENARIO or sim:SCENARIO:SEED (a whole number >= 0)")
        scenarios.default_config(scenario)  # an unknown scenario refused by name
        return scenarios.simulate(scenario, int(rest[0]) if rest else 0)
    if recording.endswith(".tlog"):
        if not Path(recording).is_file():
            raise InputError(f"{recording}: no such file")
        return tlog_packets(Path(recording), True)
    from .run import read_calibration, read_input

    return read_input(recording, read_calibration(calib) if calib else None)


def replay(recording: str, to: str, vo_to: str | None = None, speed: float = 1.0, loss: float = 0.0,
           duplicate: float = 0.0, reorder: float = 0.0, seed: int = 0, record: str | None = None,
           duration_s: float | None = None, vo_loss: tuple[float, float] | None = None,
           calib: str | None = None, linger_s: float = 0.5) -> dict:
    """Play ``recording`` to ``to`` (the VO to ``vo_to``, else on the same link); what was sent."""
    src = load_recording(recording, calib)
    if isinstance(src, list):
        packets = src
    else:
        ds = with_vo_loss(src, *vo_loss) if vo_loss else src
        packets = pack(flight_messages(ds, vo_channel=VO if vo_to else FC))
    if duration_s is not None:
        packets = [p for p in packets if p.t_s - packets[0].t_s <= duration_s]
    stats = ReplayStats()
    packets = impair(packets, loss, duplicate, reorder, seed, stats)
    play(packets, to, vo_to, speed, Path(record) if record else None, stats, linger_s=linger_s)
    return {"sent": stats.sent, "dropped": stats.dropped, "duplicated": stats.duplicated, "reordered": stats.reordered,
            "received_back": stats.received, "timesync_answered": stats.timesync_answered, "by_kind": stats.by_kind,
            "flight_s": packets[-1].t_s - packets[0].t_s if packets else 0.0}


__all__ = ["Packet", "ReplayStats", "flight_messages", "impair", "load_recording", "pack", "play", "replay",
           "tlog_packets", "with_vo_loss"]
