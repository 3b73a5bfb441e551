"""``uavpose live``: the estimator on a companion computer, the sensors from the flight controller
over MAVLink, the pose back as external vision (docs/design.md section 15).

:func:`run_live` opens the links (pymavlink), requests the stream rates, logs every frame it
receives (:class:`uavpose.io.mavlink_link.MessageLog`), hands the samples the link checks let
through (:class:`~uavpose.io.mavlink_link.LinkFilter`) to the session
(:class:`uavpose.app.live_session.LiveSession`) and sends what it returns as ``ODOMETRY`` (or
``VISION_POSITION_ESTIMATE``). It answers and sends TIMESYNC, sends a 1 Hz HEARTBEAT and the
session's status lines to ``announce``. It ends at SIGINT/SIGTERM (or after ``idle_exit_s``
without a message) and then writes the run folder (:mod:`uavpose.app.live_folder`).
"""

from __future__ import annotations

import queue
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.mavlink import COMP_ID_VIO, IMU_PRIORITY, decode, odometry_message, usec, vision_position_message
from ..io.mavlink_link import LinkFilter, MessageLog, open_connection
from .live_clock import ClockOffset
from .live_session import LiveOptions, LiveSession

STREAMS = {105: 5000, 132: 50000, 30: 20000}  # HIGHRES_IMU 200 Hz, DISTANCE_SENSOR 20 Hz, ATTITUDE 50 Hz [us]
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAX_BATCH = 500  # samples taken from the inbox per step


@dataclass(frozen=True)
class LiveArgs:
    """What the receive loop needs (the estimator's options are the session's, LiveOptions)."""

    mavlink: str
    vo_in: str | None = None
    output: str = "odometry"  # or "vision-position"
    stamp: str = "companion"  # ODOMETRY time_usec on the companion's clock, or "autopilot"
    system: int = 1  # the autopilot's system id
    idle_exit_s: float | None = None
    status_every_s: float = 5.0


@dataclass
class LiveRun:
    """What a session did, for the summary and the benchmark."""

    session: LiveSession
    links: dict
    log_path: Path
    clock: ClockOffset = field(default_factory=ClockOffset)
    latency_s: list = field(default_factory=list)
    imu_arrivals: deque = field(default_factory=lambda: deque(maxlen=400))
    odometry_sent: int = 0
    imu_other_source: int = 0
    stream_requests: int = 0
    timesync_answers: int = 0
    cpu_s: float = 0.0
    wall_s: float = 0.0
    stalls: int = 0


class _Loop:
    def __init__(self, args: LiveArgs, session: LiveSession, log_path: Path, announce) -> None:
        self.args, self.announce = args, announce
        self.fc = open_connection(args.mavlink, "--mavlink", args.system, COMP_ID_VIO)
        self.vo = open_connection(args.vo_in, "--vo-in", args.system, COMP_ID_VIO) if args.vo_in else None
        links = {"mavlink": LinkFilter(args.system)}
        if self.vo is not None:
            links["vo_in"] = LinkFilter(None)
        self.run = LiveRun(session, links, log_path)
        self.log = MessageLog(log_path)
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.stop = threading.Event()
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.best_imu = 0
        self.requested = False
        self.last_msg_s = None
        self.next_beat = 0.0
        self.reader.start()

    def _read(self) -> None:
        """The reader thread: datagrams (or bytes) of both links with their arrival time into the
        inbox, in the order they are read (one thread, so the links keep their relative order),
        and so that no socket buffer overflows while the estimator computes."""
        conns = {c.fd: (c, name) for c, name in ((self.fc, "mavlink"), (self.vo, "vo_in")) if c is not None}
        for conn, _ in conns.values():
            port = getattr(conn, "port", None)
            if isinstance(port, socket.socket):
                try:
                    port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
                except OSError:
                    pass
        while not self.stop.is_set():
            ready, _, _ = select.select(list(conns), [], [], 0.05)
            for fd in ready:
                conn, name = conns[fd]
                while data := conn.recv():
                    self.inbox.put((time.monotonic(), name, data))

    def step(self, timeout_s: float = 0.02) -> bool:
        """Read what arrived (or wait ``timeout_s``); False when the session should end."""
        conns = {"mavlink": self.fc, "vo_in": self.vo}
        samples: list = []
        try:
            item = self.inbox.get(timeout=timeout_s)
            while True:
                arrival, name, data = item
                for m in conns[name].mav.parse_buffer(data) or []:
                    samples += self._message(m, name, arrival)
                if len(samples) >= MAX_BATCH:  # behind: the heartbeat and the status go on meanwhile
                    break
                item = self.inbox.get_nowait()
        except queue.Empty:
            pass
        self.log.flush()
        # What arrived together goes in in stamp order (the IMU first on a tie, as in the pipeline):
        # two links read one after the other keep no order between them.
        samples.sort(key=lambda x: (x[0].t_s, x[0].kind != "imu"))
        for s, arrival in samples:
            pose = self.run.session.on_sample(s, arrival)
            if pose is not None:
                self._send(pose)
        now = time.monotonic()
        if self.inbox.empty():  # caught up: no IMU in the inbox either, a stall is the stream's
            self.run.session.tick(now)
        self._housekeeping(now)
        for line in self.run.session.take_status():
            self.run.stalls += line.startswith("stalled")
            self.announce(line)
        idle = self.args.idle_exit_s
        return not (idle is not None and self.last_msg_s is not None and self.inbox.empty()
                    and now - self.last_msg_s > idle)

    def _message(self, m, link: str, arrival: float) -> list:
        """Log and check one message; its samples with their arrival time."""
        run = self.run
        if m.get_type() != "BAD_DATA":
            self.log.write(m.get_msgbuf())
            self.last_msg_s = arrival
        if not run.links[link].accept(m):
            return []
        kind = m.get_type()
        if kind == "TIMESYNC":
            self._timesync(m, arrival)
            return []
        if kind == "HEARTBEAT" and link == "mavlink" and not self.requested:
            self._request_streams()
        if kind in IMU_PRIORITY:
            if IMU_PRIORITY[kind] < self.best_imu:
                run.imu_other_source += 1  # a better IMU message is streaming: this one is not used
                return []
            self.best_imu = IMU_PRIORITY[kind]
        out = []
        for s in decode(m):
            if (s.kind == "vo") != (link == "vo_in"):
                continue  # VO only from --vo-in; an autopilot's own ODOMETRY is not a VO
            if s.kind == "imu":
                run.clock.observe(arrival, s.t_s)
                run.imu_arrivals.append((s.t_s, arrival))
            out.append((s, arrival))
        return out

    def _send(self, pose) -> None:
        run = self.run
        if self.args.stamp == "autopilot":
            t_us = usec(pose.t_s)
        else:
            off, _ = run.clock.offset(time.monotonic())
            t_us = usec(pose.t_s + (off or 0.0))
        mav = self.fc.mav
        msg = odometry_message(mav, pose, t_us) if self.args.output == "odometry" else vision_position_message(mav, pose, t_us)
        self.fc.mav.send(msg)
        sent = time.monotonic()
        run.odometry_sent += 1
        arrival = next((a for t, a in reversed(run.imu_arrivals) if abs(t - pose.t_s) < 1e-7), None)
        if arrival is not None:
            run.latency_s.append(sent - arrival)

    def _timesync(self, m, arrival: float) -> None:
        if m.tc1 == 0:  # the autopilot asks: our clock back
            self.fc.mav.timesync_send(time.monotonic_ns(), m.ts1)
            self.run.timesync_answers += 1
        else:  # an answer to ours, timed by its arrival (not by when the loop got to it)
            self.run.clock.answer(m.ts1, m.tc1, int(arrival * 1e9))

    def _request_streams(self) -> None:
        for msg_id, interval_us in STREAMS.items():
            self.fc.mav.command_long_send(self.args.system, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                                          0, 0, 0, 0, 0)
            self.run.stream_requests += 1
        self.requested = True

    def _housekeeping(self, now: float) -> None:
        if now < self.next_beat:
            return
        self.next_beat = now + 1.0
        self.fc.mav.heartbeat_send(18, 8, 0, 0, 4)  # onboard controller, no autopilot, active
        if self.run.session.online is not None or self.run.session.phase != "wait":
            self.fc.mav.timesync_send(0, self.run.clock.request(time.monotonic_ns()))

    def close(self) -> None:
        self.stop.set()
        self.reader.join(1.0)
        for c in (self.fc, self.vo):
            if c is not None:
                c.close()


def run_live(args: LiveArgs, session: LiveSession, log_path: Path, announce=None) -> LiveRun:
    """The session until SIGINT/SIGTERM (KeyboardInterrupt) or ``idle_exit_s`` without a message.
    Returns what it did; the session is finished (everything buffered fused)."""
    announce = announce or (lambda _line: None)
    cpu0, wall0 = time.process_time(), time.monotonic()
    loop = _Loop(args, session, log_path, announce)
    try:
        announce(f"listening on {args.mavlink}" + (f", VO from {args.vo_in}" if args.vo_in else "")
                 + f"; message log {log_path}")
        last_status = time.monotonic()
        while loop.step():
            if time.monotonic() - last_status >= args.status_every_s:
                last_status = time.monotonic()
                announce(status_line(loop.run))
    except KeyboardInterrupt:
        pass
    finally:
        loop.log.close()
        loop.close()
    run = loop.run
    run.cpu_s, run.wall_s = time.process_time() - cpu0, time.monotonic() - wall0
    session.finish()
    return run


def status_line(run: LiveRun) -> str:
    s = run.session
    fc = run.links["mavlink"].counts
    off, src = run.clock.offset(time.monotonic())
    t = s.buf.imu[-1][0] if s.buf.imu else float("nan")
    return (f"phase {s.phase}{' (stalled)' if s.stalled else ''}: t {t:.2f} s, imu {len(s.buf.imu)}, sent {run.odometry_sent}, "
            f"lost {fc.lost}, bad {fc.bad_crc + fc.bad_data}, clock offset "
            + ("n/a" if off is None else f"{off:.4f} s ({src})"))


def latency_stats(latency_s: list) -> dict:
    if not latency_s:
        return {"n": 0, "p50_ms": None, "p99_ms": None, "max_ms": None}
    a = 1e3 * np.asarray(latency_s)
    return {"n": int(len(a)), "p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max())}


__all__ = ["LiveArgs", "LiveOptions", "LiveRun", "latency_stats", "run_live", "status_line"]
