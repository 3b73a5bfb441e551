"""The live session in-process (no sockets): the simulated flight as the MAVLink wire carries it,
through :class:`uavpose.app.live_session.LiveSession`; its fused output against the offline
pipeline on the same samples, the ``--now`` output, a forced VO loss, duplicated IMU bursts, bad IMU
samples, late measurements (fused at their stamps by the streaming estimator's rewind), a stall."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uavpose.align import find_static_window
from uavpose.app.live_session import LiveOptions, LiveSession
from uavpose.app.replay_mavlink import flight_messages, pack, with_vo_loss
from uavpose.dataset import ImuStream, MagStream, RangeStream, Truth, VoStream
from uavpose.io.mavlink import Sample, decode, mavlink_module
from uavpose.online import OnlineEstimator
from uavpose.online.predictor import OutputPredictor
from uavpose.pipeline import run_pipeline
from uavpose.sim.scenarios import simulate

FLIGHT_S = 16.0  # the take-off's scale is accepted near 10.7 s; fused from then


def _cut(ds, t_end):
    """The first ``t_end`` seconds of a simulated flight."""
    def sel(t):
        return t <= t_end
    v = ds.vo
    k = sel(v.t_s)
    return dataclasses.replace(
        ds, imu=ImuStream(ds.imu.t_s[sel(ds.imu.t_s)], ds.imu.gyro_rad_s[sel(ds.imu.t_s)], ds.imu.acc_m_s2[sel(ds.imu.t_s)]),
        mag=MagStream(ds.mag.t_s[sel(ds.mag.t_s)], ds.mag.field_B[sel(ds.mag.t_s)]),
        range=RangeStream(ds.range.t_s[sel(ds.range.t_s)], ds.range.range_m[sel(ds.range.t_s)]),
        vo=VoStream(v.t_s[k], v.p_VC[k], v.q_VC[k], v.segment[k], v.t_arrival_s[k]),
        truth=Truth(ds.truth.t_s[sel(ds.truth.t_s)], ds.truth.p_WB[sel(ds.truth.t_s)], ds.truth.q_WB[sel(ds.truth.t_s)]))


@pytest.fixture(scope="module")
def flight():
    return _cut(simulate("short-flight", 0), FLIGHT_S)


def wire_samples(ds, duplicate_imu_burst=None):
    """(arrival time, sample) of every message of ``ds`` as a receiver decodes it, in send order;
    ``duplicate_imu_burst`` = (t0, n): the n IMU messages from t0 on sent twice more (new sequence numbers)."""
    msgs = flight_messages(ds, vo_channel="fc")
    if duplicate_imu_burst is not None:
        t0, n = duplicate_imu_burst
        i = next(i for i, (t, _, m) in enumerate(msgs) if t >= t0 and m.get_type() == "HIGHRES_IMU")
        burst = [x for x in msgs[i:] if x[2].get_type() == "HIGHRES_IMU"][:n]
        msgs = msgs[:i + 2 * n] + burst + burst + msgs[i + 2 * n:]
    parser = mavlink_module().MAVLink(None)
    out = []
    for p in pack(msgs):
        for m in parser.parse_buffer(p.buf) or []:
            out += [(p.t_s, s) for s in decode(m)]
    return out


def feed(calib, samples, options=LiveOptions()):
    sess = LiveSession(calib, options)
    sent = [pose for t, s in samples if (pose := sess.on_sample(s, t)) is not None]
    sess.finish()
    return sess, sent


@pytest.mark.slow
def test_fused_output_is_the_offline_pipeline_on_the_same_samples(flight):
    samples = wire_samples(flight)
    sess, sent = feed(flight.calib, samples)
    assert sess.phase == "fuse" and len(sent) > 200
    assert np.allclose(np.diff([p.t_s for p in sent]), 0.02)  # 50 Hz
    # the window found on the recent samples only is the one the whole record gives
    whole = find_static_window(sess.dataset().imu, sess.cfg)
    assert (whole.t_start_s, whole.t_end_s) == (sess.window.t_start_s, sess.window.t_end_s)
    res = run_pipeline(sess.dataset(), sess.cfg, align_window=sess.window)
    idx = np.searchsorted(res.t_s, [p.t_s for p in sent])
    assert np.array_equal(res.t_s[idx], [p.t_s for p in sent])
    assert np.abs(res.p_WB[idx] - np.array([p.p_WB for p in sent])).max() < 1e-9
    assert np.abs(np.abs(np.sum(res.q_WB[idx] * np.array([p.q_WB for p in sent]), axis=1)) - 1).max() < 1e-12
    assert np.allclose(res.sigma[idx, 0:3] ** 2, [np.diag(p.P_pose)[:3] for p in sent], rtol=1e-9)
    # nothing before the scale: the first pose at (or just after) the first VO fused
    assert sent[0].t_s >= sess.online.estimator.fusing_since_s - 0.1 - 1e-9
    # the session took the wire's samples: the same counts as the offline run of them
    assert res.counts["vo"].used == sess.online.counts["vo"].used
    assert sess.online.rewinds == 0 and all(c.late == 0 for c in sess.online.counts.values())


@pytest.mark.slow
def test_now_output_is_the_fused_filter_propagated_to_the_newest_sample(flight):
    """``--now``: each pose is the fusion filter, as it stood when the pose was sent, carried through
    the IMU samples after it to the newest one by the output predictor (the previous increments of
    coning and sculling included)."""
    samples = wire_samples(flight)
    _, fused = feed(flight.calib, samples)
    sess = LiveSession(flight.calib, LiveOptions(now=True))
    now, worst = [], 0.0
    for t, s in samples:
        pose = sess.on_sample(s, t)
        if pose is None:
            continue
        now.append(pose)
        if len(now) % 25 == 1:  # against an output predictor of its own from the fusion filter then
            kf = sess.online.estimator.kf
            imu = [x for x in sess.buf.imu if kf.t_s < x[0] <= pose.t_s]
            pred = OutputPredictor(kf)
            p, q, v, P_diag = pred.propagate(np.array([x[0] for x in imu]), np.array([x[1] for x in imu]),
                                             np.array([x[2] for x in imu]))
            assert pose.t_s == imu[-1][0] == sess.online.t_s
            worst = max(worst, np.abs(pose.p_WB - p).max(), np.abs(pose.v_WB - v).max(), np.abs(pose.q_WB - q).max())
            assert np.allclose(np.diag(pose.P_pose), P_diag[:6], rtol=1e-9, atol=0.0)
    sess.finish()
    assert len(now) > 200 and worst < 1e-9
    lag = np.median([p.t_s for p in now][:50]) - np.median([p.t_s for p in fused][:50])
    assert lag == pytest.approx(0.1, abs=0.011)
    res = run_pipeline(sess.dataset(), sess.cfg, align_window=sess.window)
    idx = np.searchsorted(res.t_s, [p.t_s for p in now])
    d = np.linalg.norm(res.p_WB[idx] - np.array([p.p_WB for p in now]), axis=1)
    assert 0 < np.sqrt(np.mean(d ** 2)) < 0.2  # INS over the lag, without its updates: not the fused state


@pytest.mark.slow
def test_reset_counter_on_a_forced_vo_loss(flight):
    lossy = with_vo_loss(flight, 13.0, 13.5)
    assert set(lossy.vo.segment.tolist()) == {0, 1}
    sess, sent = feed(flight.calib, wire_samples(lossy))
    before = [p.reset_counter for p in sent if p.t_s < 13.0]
    after = [p.reset_counter for p in sent if p.t_s > 13.6]
    assert before and set(before) == {0}
    assert after and set(after) == {1}
    assert sess.reset_counter == 1


@pytest.mark.slow
def test_a_duplicated_imu_burst_is_counted_and_never_fused(flight):
    clean_sess, clean = feed(flight.calib, wire_samples(flight))
    sess, sent = feed(flight.calib, wire_samples(flight, duplicate_imu_burst=(12.0, 40)))
    assert sess.counts["imu_duplicate"] + sess.counts["imu_out_of_order"] == 80
    assert len(sess.buf.imu) == len(clean_sess.buf.imu)
    assert np.abs(np.array([p.p_WB for p in sent]) - np.array([p.p_WB for p in clean])).max() == 0.0


def _static_estimator():
    from uavpose.align import AlignmentResult, StaticWindow
    from uavpose.config import Config
    from uavpose.dataset import Calibration
    from uavpose.estimator import Estimator
    from uavpose.filter.eskf import Eskf, NominalState

    x = NominalState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3))
    kf = Eskf(x, np.eye(15) * 1e-4, 0.0, np.zeros(3), np.array([0, 0, 9.81]))
    return Estimator(Config(), Calibration(T_BR=np.diag([1.0, -1.0, -1.0, 1.0])),
                     AlignmentResult(StaticWindow(-2.0, 0.0), np.eye(3), kf, False), ground_z_m=-1.0)


def test_measurements_later_than_the_lag_are_fused_at_their_time_and_older_than_the_horizon_counted_late(monkeypatch):
    """The live session's estimator (lag 0.05 s, horizon 0.5 s): a range within the lag waits and
    is fused at its stamp; one that comes after the output passed its stamp (later than in order)
    is fused at its stamp too, by a rewind, not counted late; one older than the horizon is late."""
    from uavpose.estimator import Estimator

    at = []  # (stamp, the filter's time) of every range update, in every copy of the estimator
    push = Estimator.push_range
    monkeypatch.setattr(Estimator, "push_range", lambda self, t, r: (at.append((t, self.kf.t_s)), push(self, t, r)))
    on = OnlineEstimator(_static_estimator(), horizon_s=0.5, lag_s=0.05)

    def imu(k0, k1):
        return [on.push_imu(0.005 * k, np.zeros(3), np.array([0, 0, 9.81])) for k in range(k0, k1)]

    assert imu(1, 11) == [None] * 10  # nothing 0.05 s old after the start yet
    out = imu(11, 13)[-1]
    assert 0.05 - 1e-9 <= on.t_s - out.t_s < 0.055
    on.push_range(0.012, 1.0)  # within the lag: waits for the output to pass it
    assert at == [] and on.pending == 1
    imu(13, 41)
    assert at == [(0.012, pytest.approx(0.012))] and on.output_t_s > 0.14
    on.push_range(0.1, 1.0)  # after the last one fused, before the output: at once
    on.push_range(0.05, 1.0)  # before the last one fused: a rewind, then 0.012, 0.05, 0.1 again in order
    assert on.rewinds == 1 and [a[0] for a in at] == [0.012, 0.1, 0.012, 0.05, 0.1]
    assert all(t == pytest.approx(kf_t) for t, kf_t in at)  # each at its own time
    imu(41, 161)
    on.push_range(0.2, 1.0)  # 0.6 s before the newest sample: beyond the horizon
    c = on.finish()["range"]
    assert (c.read, c.late, c.used + c.gated) == (4, 1, 3)


def _bad_imu_session(flight):
    samples = wire_samples(flight)
    i = next(k for k, (t, s) in enumerate(samples) if s.kind == "imu" and s.t_s > 12.0)  # after the start
    t0 = samples[i][1].t_s
    nan = Sample("imu", t0 + 0.001, np.array([np.nan, 0.0, 0.0]), np.array([0.0, 0.0, 9.8]))
    wild = Sample("imu", t0 + 0.002, np.zeros(3), np.array([0.0, 0.0, 1e4]))
    return samples[:i + 1] + [(samples[i][0], nan), (samples[i][0], wild)] + samples[i + 1:]


@pytest.mark.slow
def test_a_nan_and_an_out_of_range_imu_sample_are_dropped_and_the_session_goes_on(flight):
    clean_sess, clean = feed(flight.calib, wire_samples(flight))
    sess, sent = feed(flight.calib, _bad_imu_session(flight))
    assert sess.phase == "fuse" and len(sent) == len(clean)
    imu = sess.online.counts["imu"]
    assert imu.dropped == clean_sess.online.counts["imu"].dropped + 2
    assert len(sess.buf.imu) == len(clean_sess.buf.imu) + 1  # the out-of-range one kept as it came, the NaN not
    # never integrated: the outputs are those without them, and the offline run of the samples agrees
    assert np.abs(np.array([p.p_WB for p in sent]) - np.array([p.p_WB for p in clean])).max() == 0.0
    res = run_pipeline(sess.dataset(), sess.cfg, align_window=sess.window)
    idx = np.searchsorted(res.t_s, [p.t_s for p in sent])
    assert np.abs(res.p_WB[idx] - np.array([p.p_WB for p in sent])).max() < 1e-9


def test_a_nan_imu_sample_before_the_start_is_counted_and_not_buffered():
    from uavpose.dataset import Calibration

    sess = LiveSession(Calibration(), LiveOptions())
    for k in range(5):
        sess.on_sample(Sample("imu", 0.005 * k, np.zeros(3), np.array([0, 0, 9.81])), 0.005 * k)
    sess.on_sample(Sample("imu", 0.026, np.zeros(3), np.array([np.nan, 0, 9.81])), 0.026)
    assert sess.counts["imu_non_finite"] == 1 and len(sess.buf.imu) == 5 and len(sess.dataset().imu) == 5


def test_a_stall_stops_the_output_and_the_imu_resumes_it():
    from uavpose.dataset import Calibration

    sess = LiveSession(Calibration(), LiveOptions())
    sess.online = object()  # started
    sess.last_imu_arrival_s = 10.0
    sess.tick(10.1)
    assert not sess.stalled
    sess.tick(10.25)
    assert sess.stalled and sess.take_status()[0].startswith("stalled: no IMU for 0.25 s")
    sess.online, sess.next_align_try_s = None, np.inf  # the IMU back (before the start: only buffered)
    sess.on_sample(Sample("imu", 1.0, np.zeros(3), np.array([0, 0, 9.81])), 10.3)
    assert not sess.stalled and sess.take_status()[0].startswith("resumed")
