"""The clock offset of the live session (app/live_clock.py)."""

from uavpose.app.live_clock import ClockOffset


def test_tracked_offset_is_the_least_delayed_sample_of_the_window():
    c = ClockOffset(window_s=10.0)
    for k, delay in enumerate([0.004, 0.001, 0.003, 0.002] * 5):
        c.observe(100.0 + 0.005 * k + delay, 0.005 * k)
    off, src = c.offset(100.2)
    assert src == "tracked" and abs(off - 100.001) < 1e-9
    c.observe(200.0 + 0.5, 100.0)  # 90 s later: the old minimum left the window
    assert abs(c.offset(200.5)[0] - 100.5) < 1e-9


def test_timesync_round_trip_and_a_slow_one_refused():
    c = ClockOffset()
    ts1 = c.request(1_000_000_000)
    assert c.answer(ts1, 5_000_000_000, 1_002_000_000)  # 2 ms round trip, autopilot 5 s at its middle
    off, src = c.offset(1.002)
    assert src == "timesync" and abs(off - (1.001 - 5.0)) < 1e-9
    ts1 = c.request(2_000_000_000)
    assert not c.answer(ts1, 6_000_000_000, 2_500_000_000)  # 0.5 s: refused
    assert not c.answer(123, 1, 2)  # not one of ours
