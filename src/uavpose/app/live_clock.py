"""The autopilot's clock on the companion's (docs/design.md section 15.2): ``offset_s`` =
companion - autopilot, from TIMESYNC round trips when the autopilot answers them, else tracked
as the smallest (arrival - stamp) of the IMU over the last ``window_s`` (the sample that waited
least in transit; a clock that drifts is followed within the window)."""

from __future__ import annotations

from collections import deque


class ClockOffset:
    def __init__(self, window_s: float = 10.0, timesync_valid_s: float = 5.0, max_rtt_s: float = 0.02) -> None:
        self.window_s, self.timesync_valid_s, self.max_rtt_s = window_s, timesync_valid_s, max_rtt_s
        self.mins: deque[tuple[float, float]] = deque()  # (arrival, arrival - stamp), increasing offsets
        self.timesync: tuple[float, float, float] | None = None  # (arrival, offset, round trip)
        self.pending: dict[int, float] = {}  # ts1 [ns] of our requests

    def observe(self, arrival_s: float, stamp_s: float) -> None:
        """One message stamped ``stamp_s`` (autopilot) that arrived at ``arrival_s`` (companion)."""
        d = arrival_s - stamp_s
        while self.mins and self.mins[-1][1] >= d:
            self.mins.pop()
        self.mins.append((arrival_s, d))
        while self.mins[0][0] < arrival_s - self.window_s:
            self.mins.popleft()

    def request(self, now_ns: int) -> int:
        """The ``ts1`` of a TIMESYNC request sent now."""
        self.pending = {k: v for k, v in self.pending.items() if now_ns - k < 5e9}
        self.pending[now_ns] = now_ns
        return now_ns

    def answer(self, ts1_ns: int, tc1_ns: int, now_ns: int) -> bool:
        """A TIMESYNC reply to one of our requests, received at ``now_ns`` (its arrival): the offset
        from its round trip, unless that took longer than ``max_rtt_s``."""
        if ts1_ns not in self.pending:
            return False
        del self.pending[ts1_ns]
        rtt = now_ns - ts1_ns
        if rtt > self.max_rtt_s * 1e9:  # a slow round trip says little about the offset
            return False
        self.timesync = (now_ns * 1e-9, ((ts1_ns + now_ns) / 2 - tc1_ns) * 1e-9, rtt * 1e-9)
        return True

    def offset(self, now_s: float) -> tuple[float | None, str]:
        """``(offset_s, source)``; None before any IMU has come."""
        if self.timesync is not None and now_s - self.timesync[0] < self.timesync_valid_s:
            return self.timesync[1], "timesync"
        if self.mins:
            return self.mins[0][1], "tracked"
        return None, "none"


__all__ = ["ClockOffset"]
