"""uavpose.online: the streaming estimator equals the batch pipeline in time order, fuses delayed
and reordered measurements at their own stamps, and refuses bad input without touching the state."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from uavpose.errors import InputError
from uavpose.online import Delay, OnlineEstimator, arrival_order, feed, start_online
from uavpose.pipeline import run_estimator, run_pipeline

sys.path.insert(0, str(Path(__file__).resolve().parent))
from online_helpers import config, short_flight  # noqa: E402

STATES = ("p_WB", "q_WB", "v_WB", "b_a", "b_g", "sigma")
DELAYED = {"vo": Delay(latency_s=0.1, shuffle_s=0.2), "range": Delay(latency_s=0.02, jitter_s=0.01, shuffle_s=0.03)}


@pytest.fixture(scope="module")
def flight():
    return short_flight()


def _innovations(est) -> list[tuple]:
    return [(i.kind, i.t_s, i.nis, i.accepted) for i in est.kf.innovations]


@pytest.mark.parametrize("model", ["white", "markov"])
def test_streaming_in_time_order_equals_the_batch_pipeline(flight, model):
    cfg = config(model)
    res = run_pipeline(flight, cfg)
    run = feed(start_online(flight, cfg), flight)
    assert run.rewinds == 0
    np.testing.assert_array_equal(run.t_s, res.t_s)
    for name in STATES:
        np.testing.assert_allclose(getattr(run, name), getattr(res, name), rtol=0.0, atol=1e-9, err_msg=name)
    assert res.counts["vo"].used > 100  # the VO is fused in this span, not only the IMU and range
    assert run.counts["vo"] == res.counts["vo"]
    t_start = flight.imu.t_s[np.searchsorted(flight.imu.t_s, res.t_s[0]) - 1]  # the alignment's last sample
    for s in ("range", "mag"):  # read before the estimator's start: unused here, not counted by the batch loop
        n_before = int((getattr(flight, s).t_s <= t_start).sum())
        on, b = run.counts[s], res.counts[s]
        assert (on.read - n_before, on.unused - n_before) == (b.read, b.unused), s
        assert (on.used, on.gated, on.late, on.dropped) == (b.used, b.gated, b.late, b.dropped), s


@pytest.mark.parametrize("model", ["white", pytest.param("markov", marks=pytest.mark.slow)])
def test_delayed_and_reordered_measurements_are_fused_at_their_stamps(flight, model):
    """VO 100-300 ms late and shuffled, range late with jitter: the rewind fuses every measurement
    at its stamp in time order, so the fusion filter runs the very updates of the batch loop."""
    cfg = config(model)
    _, est = run_estimator(flight, cfg)
    on = start_online(flight, cfg)
    run = feed(on, flight, DELAYED, seed=1)
    assert run.rewinds > 100
    assert _innovations(on.estimator) == _innovations(est)
    assert all(c.late == 0 and c.dropped == 0 for c in run.counts.values())
    assert run.counts["vo"] == est.counts["vo"]
    # what was emitted is what was known then: not rewritten by the rewinds, so not the batch's
    # outputs once the VO is fused, though close (the VO is 0.1-0.3 s late, the range 20-50 ms)
    res = run_pipeline(flight, cfg)
    fused = run.t_s > est.fusing_since_s + 0.5
    assert not np.array_equal(run.p_WB[fused], res.p_WB[fused])
    assert np.abs(run.p_WB[fused] - res.p_WB[fused]).max() < 0.5


def test_arrival_order_is_seeded_and_delays_each_stream_as_told(flight):
    t_from = 10.0
    a = arrival_order(flight, t_from, DELAYED, seed=3)
    b = arrival_order(flight, t_from, DELAYED, seed=3)
    c = arrival_order(flight, t_from, DELAYED, seed=4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and not np.array_equal(a[2], c[2])
    t_arr, code, row = a
    assert np.all(np.diff(t_arr) >= 0)
    vo = code == 2
    lag = t_arr[vo] - flight.vo.t_s[row[vo]]
    assert 0.1 <= lag.min() and lag.max() < 0.3 and np.any(np.diff(row[vo]) < 0)  # shuffled
    imu = code == 0
    assert np.array_equal(t_arr[imu], flight.imu.t_s[row[imu]]) and flight.imu.t_s[row[imu]].min() > t_from
    with pytest.raises(InputError, match="unknown stream"):
        arrival_order(flight, t_from, {"gps": Delay()})


# ------------------------------------------------------------------ bad input


def _state(on: OnlineEstimator):
    kf = on.estimator.kf
    return kf.x.as_vector().copy(), kf.P.copy(), on.pending, len(kf.innovations)


def _same(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.fixture()
def started(flight):
    """An estimator fed up to 11 s (fusing the VO), and the rest of the flight's arrivals."""
    on = start_online(flight, config())
    t_arr, code, row = arrival_order(flight, on.t_s)
    _push(on, flight, code[t_arr <= 11.0], row[t_arr <= 11.0])
    return on, code[t_arr > 11.0], row[t_arr > 11.0]


def _push(on, ds, code, row) -> list:
    out = []
    for c, i in zip(code.tolist(), row.tolist()):
        if c == 0:
            out.append(on.push_imu(ds.imu.t_s[i], ds.imu.gyro_rad_s[i], ds.imu.acc_m_s2[i]))
        elif c == 1:
            on.push_range(ds.range.t_s[i], ds.range.range_m[i])
        elif c == 2:
            on.push_vo(ds.vo.t_s[i], ds.vo.p_VC[i], ds.vo.q_VC[i], int(ds.vo.segment[i]))
        else:
            on.push_mag(ds.mag.t_s[i], ds.mag.field_B[i])
    return out


BAD = {  # what, how it is pushed (t: the newest IMU time), the count it lands in
    "future stamp": (lambda on, t: on.push_vo(t + on.horizon_s + 0.01, np.zeros(3), [1.0, 0, 0, 0]), "vo", "dropped"),
    "NaN stamp": (lambda on, t: on.push_range(math.nan, 1.0), "range", "dropped"),
    "stamp not a number": (lambda on, t: on.push_range("soon", 1.0), "range", "dropped"),
    "back beyond the horizon": (lambda on, t: on.push_vo(t - on.horizon_s - 0.5, np.zeros(3), [1.0, 0, 0, 0]), "vo", "late"),
    "wrong shape": (lambda on, t: on.push_mag(t, [1.0, 2.0]), "mag", "dropped"),
    "IMU NaN": (lambda on, t: on.push_imu(t + 0.001, [math.nan, 0, 0], [0, 0, 9.8]), "imu", "dropped"),
    "IMU back in time": (lambda on, t: on.push_imu(t - 0.1, [0, 0, 0], [0, 0, 9.8]), "imu", "dropped"),
    "IMU beyond its range": (lambda on, t: on.push_imu(t + 0.001, [0, 0, 0], [0, 0, 1e4]), "imu", "dropped"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_counted_warned_once_never_fused(started, case, caplog):
    on, _, _ = started
    push, stream, count = BAD[case]
    before, counts = _state(on), on.counts
    with caplog.at_level(logging.WARNING, logger="uavpose.online"):
        for _ in range(3):
            push(on, on.t_s)
    assert _same(_state(on), before)
    after = on.counts
    assert getattr(after[stream], count) == getattr(counts[stream], count) + 3
    assert after[stream].read == counts[stream].read + 3
    assert len([r for r in caplog.records if r.name.startswith("uavpose.online")]) == 1


def test_bad_input_leaves_every_later_output_as_without_it(flight, started):
    """Each kind of bad input pushed between good samples: the outputs are those of the clean feed."""
    clean = start_online(flight, config())
    t_arr, code, row = arrival_order(flight, clean.t_s)
    want = _push(clean, flight, code, row)[int((t_arr <= 11.0)[code == 0].sum()):]
    on, code, row = started
    got = []
    for j, (c, i) in enumerate(zip(code.tolist(), row.tolist())):
        got += _push(on, flight, np.array([c]), np.array([i]))
        if c == 0 and j % 50 == 0:
            for push, _, _ in BAD.values():
                push(on, on.t_s)
    assert len(got) == len(want)
    for g, w in zip(got, want):
        assert g.t_s == w.t_s and np.array_equal(g.p_WB, w.p_WB) and np.array_equal(g.sigma, w.sigma)


def test_without_measurements_the_buffer_stays_within_the_horizon(flight):
    """IMU alone for 6 s: the fusion filter follows two horizons behind, the buffer holds no more."""
    on = start_online(flight, config())
    k = np.flatnonzero(flight.imu.t_s > on.t_s)[:1200]
    for i in k:
        on.push_imu(flight.imu.t_s[i], flight.imu.gyro_rad_s[i], flight.imu.acc_m_s2[i])
    assert on.t_s - on.estimator.kf.t_s <= 2.0 * on.horizon_s + 0.01
    assert on.buffered["imu"] <= (2.0 * on.horizon_s + 0.02) * 200
    on.push_range(on.t_s - 0.45, 1.0)  # inside the horizon: fused (at once, or by a rewind)
    assert on.estimator.counts["range"].read == 1 and on.counts["range"].late == 0
