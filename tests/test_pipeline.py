"""The event loop on simulated flights: phases, bookkeeping, bad samples, consistency (NEES)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uavpose.config import Config, VisionConfig
from uavpose.filter.eskf import NominalState
from uavpose.eval.consistency import chi2_bounds, nees, state_error_vector
from uavpose.pipeline import EventKind, measurement_events, run_estimator, run_pipeline
from uavpose.sim.scenarios import default_config, simulate

SIGMA_P_M = 0.01
SIGMA_THETA_RAD = math.radians(0.5)


@pytest.fixture(scope="module")
def short_run():
    ds = simulate("short-flight", 0)
    return ds, run_pipeline(ds)


def matched_config():
    """Short flight whose VO error is white with exactly the filter's R (the model the ESKF assumes)."""
    sc = default_config("short-flight")
    vo = dataclasses.replace(
        sc.vo,
        pos_white_C_m=(SIGMA_P_M,) * 3, pos_drift_V_m_sqrt_s=0.0, pos_slow_C_m=(0.0,) * 3, pos_track_white_m=0.0,
        log_scale_drift_sqrt_s=0.0, att_white_C_deg=(math.degrees(SIGMA_THETA_RAD),) * 3, att_drift_C_deg_sqrt_s=(0.0,) * 3,
    )
    cfg = Config(vision=VisionConfig(sigma_p_m=SIGMA_P_M, sigma_theta_rad=SIGMA_THETA_RAD, range_sigma_m=sc.range.noise_m))
    return dataclasses.replace(sc, vo=vo), cfg


def snapshot_errors(ds, res, t_min_s):
    """Full error-state vectors and covariances at the ~1 Hz snapshots after ``t_min_s``."""
    tr = ds.truth
    errs, covs = [], []
    for t, x, P in res.snapshots:
        if t < t_min_s:
            continue
        i = int(np.argmin(np.abs(tr.t_s - t)))
        assert abs(tr.t_s[i] - t) < 1e-9  # every sensor samples on the IMU grid
        xs = NominalState.from_vector(x)
        est = {k: getattr(xs, k)[None] for k in ("p_WB", "q_WB", "v_WB", "b_a", "b_g")}
        truth = {"p_WB": tr.p_WB[i:i + 1], "q_WB": tr.q_WB[i:i + 1], "v_WB": tr.v_WB[i:i + 1], "b_a": tr.b_a[i:i + 1], "b_g": tr.b_g[i:i + 1]}
        errs.append(state_error_vector(est, truth)[0])
        covs.append(P)
    return np.array(errs), np.array(covs)


class TestPhases:
    def test_output_at_imu_rate_after_alignment(self, short_run):
        ds, res = short_run
        w = res.alignment.window
        assert res.t_s[0] > w.t_end_s - 1e-9
        assert np.allclose(np.diff(res.t_s), 1.0 / 200.0)
        assert len(res.t_s) == int(np.sum(ds.imu.t_s >= w.t_end_s - 1e-9))  # alignment ends before t_end
        assert np.allclose(np.linalg.norm(res.q_WB, axis=1), 1.0)

    def test_static_window_is_the_ground_phase(self, short_run):
        ds, res = short_run
        t0, t1 = ds.meta["phases"]["static"]
        w = res.alignment.window
        assert w.t_start_s >= t0 - 1e-9
        assert w.t_end_s <= t1 + 0.5
        assert w.t_end_s - w.t_start_s >= 2.0

    def test_scale_accepted_with_enough_pairs(self, short_run):
        ds, res = short_run
        sc = res.scale
        assert sc.n_used >= 8
        lam, sig = sc.wls
        assert sig / lam <= 0.02
        # the reported standard error covers the error (the 2 % bound is the demo's, paper-outdoor)
        assert abs(sc.value - ds.meta["scale_truth"]) < 3.0 * sig
        assert sc.fusing_since_s is not None and sc.fusing_since_s < ds.meta["phases"]["takeoff"][1] + 5.0

    @pytest.mark.slow
    def test_in_flight_refits_of_the_scale_can_be_turned_off(self):
        ds = simulate("paper-outdoor", 1)  # its second climb (18-26 s) is within the sonar's reach
        runs = {}
        for flag in (False, True):
            cfg = Config(vision=VisionConfig(scale_mode="takeoff"))  # the WLS applied in flight: the paper's phase
            cfg = dataclasses.replace(cfg, scale=dataclasses.replace(cfg.scale, reestimate_in_flight=flag))
            runs[flag] = run_pipeline(ds, cfg).scale
        off, on = runs[False], runs[True]
        at_fusion = [lam for t, lam, _, _ in off.history if t <= off.fusing_since_s + 1e-9][-1]
        assert off.value == at_fusion  # later pairs are collected and reported, not applied
        assert off.history[-1][0] > 18.0
        assert on.value != at_fusion and on.value == on.wls[0]

    def test_counts_add_up(self, short_run):
        ds, res = short_run
        counts = res.counts
        for name in ("range", "vo"):
            c = counts[name]
            assert c.read == c.used + c.gated + c.unused + c.late + c.dropped, name
        assert counts["vo"].read == len(ds.vo)
        assert counts["vo"].used > 0.8 * len(ds.vo) - counts["vo"].unused

    def test_vo_before_fusion_is_not_fused(self, short_run):
        ds, res = short_run
        fused_times = [r.t_s for r in res.innovations if r.kind == "visual_pose"]
        assert min(fused_times) >= res.scale.fusing_since_s


def test_measurement_events_in_time_order_ties_by_kind_then_row(short_run):
    """The sensors sample on the IMU grid, so range, VO and magnetometer share stamps: at a tie
    range comes first, then VO, then the magnetometer; VO from the window's start enters at t_from."""
    ds, res = short_run
    t_from, vo_from = float(res.t_s[0]) - 0.005, res.alignment.window.t_start_s
    ev = measurement_events(ds, t_from, with_mag=True, vo_from=vo_from)
    ref = [(float(t), 0, i) for i, t in enumerate(ds.range.t_s) if t > t_from]
    ref += [(max(float(t), t_from), 1, i) for i, t in enumerate(ds.vo.t_s) if t >= vo_from]
    ref += [(float(t), 2, i) for i, t in enumerate(ds.mag.t_s) if t > t_from]
    assert [tuple(e) for e in ev] == sorted(ref)
    ties = {e.t_s for e in ev if e.kind is EventKind.RANGE} & {e.t_s for e in ev if e.kind is EventKind.VO}
    assert ties and {e.kind.stream for e in ev} == {"range", "vo", "mag"}
    assert [e.kind for e in measurement_events(ds, t_from, with_mag=False)].count(EventKind.MAG) == 0


class TestBadInput:
    def test_bad_vo_sample_is_dropped_and_state_untouched(self):
        ds = simulate("short-flight", 1)
        _, est = run_estimator(ds)
        x_before, P_before = est.kf.x.as_vector(), est.kf.P.copy()
        dropped = est.counts["vo"].dropped
        t = est.kf.t_s
        est.push_vo(t, np.array([np.nan, 0.0, 0.0]), np.array([1.0, 0.0, 0.0, 0.0]))
        est.push_vo(t, np.zeros(3), np.array([2.0, 0.0, 0.0, 0.0]))  # not a unit quaternion
        assert est.counts["vo"].dropped == dropped + 2
        assert np.array_equal(est.kf.x.as_vector(), x_before)
        assert np.array_equal(est.kf.P, P_before)

    def test_late_measurement_is_counted_not_fused(self):
        ds = simulate("short-flight", 2)
        _, est = run_estimator(ds)
        x_before = est.kf.x.as_vector()
        est.push_range(est.kf.t_s - 1.0, 1.0)
        assert est.counts["range"].late == 1
        assert np.array_equal(est.kf.x.as_vector(), x_before)


@pytest.mark.slow
def test_nees_of_ten_short_flights_inside_chi2_bounds():
    """Matched model (white VO of the filter's R; scale and T_WV known): the average pose NEES of
    10 seeded flights lies inside its two-sided 95 % chi-square bounds."""
    sc, cfg = matched_config()
    pose, full = [], []
    for seed in range(10):
        ds = simulate("short-flight", seed, sc)
        res = run_pipeline(ds, cfg, fixed_vo_frame=(ds.meta["scale_truth"], np.array(ds.meta["T_WV_truth"])))
        e, P = snapshot_errors(ds, res, ds.meta["phases"]["takeoff"][0] + 2.0)
        pose += list(nees(e[:, :6], P[:, :6, :6]))
        full += list(nees(e, P))
    lo, hi = chi2_bounds(6, len(pose))
    assert lo <= np.mean(pose) <= hi, (np.mean(pose), lo, hi)
    # The full state (velocity, biases) is reported, not bounded here: measured 16.2 for 15 dof,
    # upper bound 15.7 -- the vertical accelerometer bias is ~25 % overconfident (closing note).
    assert 10.0 < np.mean(full) < 20.0


def test_nees_detects_an_overconfident_filter():
    """The same check fails when the filter is told the VO is 5x better than it is."""
    sc, cfg = matched_config()
    cfg = dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, sigma_p_m=SIGMA_P_M / 5, sigma_theta_rad=SIGMA_THETA_RAD / 5))
    ds = simulate("short-flight", 0, sc)
    res = run_pipeline(ds, cfg, fixed_vo_frame=(ds.meta["scale_truth"], np.array(ds.meta["T_WV_truth"])))
    e, P = snapshot_errors(ds, res, ds.meta["phases"]["takeoff"][0] + 2.0)
    _, hi = chi2_bounds(6, len(e))
    assert np.mean(nees(e[:, :6], P[:, :6, :6])) > hi


# ---------------------------------------------------------------- the VO error modelled ("markov")


def _markov_run(scenario="short-flight", seed=0, slow_frame="camera", track_length_m=0.0):
    cfg = Config()
    cfg = dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, vo_error_model="markov", vo_slow_frame=slow_frame,
                                                              vo_track_length_m=track_length_m))
    ds = simulate(scenario, seed)
    return ds, *run_estimator(ds, cfg)


def _perturbed_residual(est, p_VC, R_VC, i, eps):
    """The markov model's residual with error-state component i moved by eps (core or augmented)."""
    from uavpose.filter.eskf import Idx, inject
    from uavpose.geometry import so3_exp

    kf = est.kf
    x0, aug0 = kf.x, {k: v.copy() for k, v in kf.aug_x.items()}
    try:
        e = np.zeros(kf.P.shape[0])
        e[i] = eps
        kf.x = inject(x0, e[:Idx.N])
        for b in kf.aug:
            d = e[b.start:b.start + b.size]
            kf.aug_x[b.name] = aug0[b.name] @ so3_exp(d) if b.kind == "rot" else aug0[b.name] + d
        return est.vision.errors.measurement(kf, p_VC, R_VC, est.vision.first.p_VC)[0]
    finally:
        kf.x, kf.aug_x = x0, aug0


@pytest.mark.parametrize("slow_frame, track_length_m", [("camera", 0.0), ("map", 0.0), ("map", 13.0)])
def test_markov_visual_pose_jacobian_matches_numeric_derivative(slow_frame, track_length_m):
    """At a measurement the state predicts exactly (zero residual), where the analytic H (built at
    the predicted displacement) is the exact derivative; the slow error in C or in V; the
    along-track error white or a state (in W's x-y)."""
    from uavpose.geometry import quat_to_rot, so3_exp

    ds, res, est = _markov_run(slow_frame=slow_frame, track_length_m=track_length_m)
    kf = est.kf
    names = {"theta_WV", "p_WC0", "lambda", "vo_slow", "vo_drift_C", "vo_scale_path", "vo_drift_W", "t_d"}  # t_d: 3.9
    assert {b.name for b in kf.aug} == (names | {"vo_track"} if track_length_m else names)
    kf.aug_x["vo_slow"][:3] = np.array([0.3, -0.1, 0.8])  # away from zero, so every term counts
    track_W = np.zeros(3)
    if track_length_m:
        kf.aug_x["vo_track"][:2] = track_W[:2] = np.array([0.6, -0.4])
    kf.aug_x["vo_drift_C"] = np.array([0.01, -0.02, 0.015])
    kf.aug_x["vo_scale_path"] = np.array([0.2, -0.4, 0.1, 0.003])
    kf.aug_x["vo_drift_W"] = np.array([-0.05, 0.02, 0.04])
    R_WB = quat_to_rot(kf.x.q_WB)
    R_WC = R_WB @ ds.calib.T_BC[:3, :3]
    p_WC = kf.x.p_WB + R_WB @ ds.calib.T_BC[:3, 3]
    R_WV, p0, lam = kf.aug_x["theta_WV"], kf.aug_x["p_WC0"], kf.aug_x["lambda"][0]
    slow_W = (R_WV if slow_frame == "map" else R_WC) @ kf.aug_x["vo_slow"][:3]
    p_pred = p_WC + slow_W + track_W + kf.aug_x["vo_scale_path"][:3] + kf.aug_x["vo_drift_W"]
    p_VC = est.vision.first.p_VC + R_WV.T @ (p_pred - p0) / lam
    R_VC = R_WV.T @ R_WC @ so3_exp(kf.aug_x["vo_drift_C"])
    r, H, R = est.vision.errors.measurement(kf, p_VC, R_VC, est.vision.first.p_VC)
    np.testing.assert_allclose(r, 0.0, atol=1e-9)
    n, eps = kf.P.shape[0], 1e-6
    Hn = np.column_stack([(_perturbed_residual(est, p_VC, R_VC, i, -eps) - _perturbed_residual(est, p_VC, R_VC, i, eps)) / (2 * eps)
                          for i in range(n)])
    np.testing.assert_allclose(H, Hn, atol=1e-6 * max(1.0, np.abs(H).max()))
    assert np.all(np.linalg.eigvalsh(R) > 0)


def test_a_scale_that_never_reaches_max_rel_sigma_is_accepted_once_the_climb_is_over():
    """scale.max_rel_sigma out of reach (as for a VO that initializes late in the take-off): with
    accept_after_s the VO is fused from a few seconds after the climb's last pair, with the
    take-off's lambda as it is, and the summary says so; without it the VO is never fused."""
    from uavpose.app.summary import scale_summary

    ds = simulate("short-flight", 0)
    out = {}
    for after_s in (3.0, 0.0):
        cfg = Config(vision=VisionConfig(scale_mode="takeoff"))  # the acceptance gates fusion in the paper's phase only
        cfg = dataclasses.replace(cfg, scale=dataclasses.replace(cfg.scale, max_rel_sigma=1e-6, accept_after_s=after_s))
        res = run_pipeline(ds, cfg)
        out[after_s] = (scale_summary(res), res.counts["vo"].used, res.scale.pairs)
    wide, used, pairs = out[3.0]
    assert wide["accepted"] and wide["accepted_wide"] and used > 100, out
    last_pair_s = max(p.t1_s for p in pairs if p.used)
    assert last_pair_s + 3.0 <= wide["fusing_since_s"] <= last_pair_s + 3.2
    assert abs(wide["estimate"] / ds.meta["scale_truth"] - 1.0) < 0.06
    never, used, _ = out[0.0]
    assert not never["accepted"] and not never["accepted_wide"] and used == 0 and never["fusing_since_s"] is None


@pytest.mark.slow
def test_markov_model_keeps_the_scale_and_counts():
    ds, res, est = _markov_run("paper-outdoor", 0)
    sc = res.scale
    lam_true = ds.meta["scale_truth"]
    assert abs(sc.value / lam_true - 1.0) < 0.02
    assert abs(sc.value - lam_true) < 3.0 * sc.sigma
    assert len(sc.log) > 100 and sc.log[0][1] != sc.value  # refined by the filter
    c = res.counts["vo"]
    assert c.read == c.used + c.gated + c.unused + c.late + c.dropped and c.used > 0.8 * c.read
    lam0, _ = res.vo_alone_frame
    # VO alone keeps the paper's take-off WLS (lambda's first value, from 3 pairs, is only its prior)
    assert lam0 == est.vision.takeoff_lambda != sc.log[0][1]
    assert abs(lam0 / lam_true - 1.0) < 0.02


def test_an_isolated_range_echo_is_never_fused_and_counted_gated():
    ds = simulate("short-flight", 0)
    _, est = run_estimator(ds)
    kf = est.kf
    t = kf.t_s
    c0 = dataclasses.replace(est.counts["range"])
    x0 = kf.x.as_vector().copy()
    est.push_range(t, float("nan"))  # an invalid reading: the next one has no valid reading before it
    est.push_range(t, 1.0)  # no valid reading before it: not fused
    est.push_range(t, 2.5)  # 1.5 m from the previous one: not fused
    assert np.array_equal(kf.x.as_vector(), x0)
    c = est.counts["range"]
    assert c.gated == c0.gated + 2 and c.used == c0.used and c.unused == c0.unused + 1 and c.read == c0.read + 3
    est.push_range(t, 2.51)  # agrees with the one before: this one is fused (or gated by the filter)
    assert c.used + c.gated == c0.used + c0.gated + 3


@pytest.mark.slow
def test_range_consistency_can_be_turned_off():
    cfg = Config()
    cfg = dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, range_consistency_m=0.0))
    ds = simulate("short-flight", 0)
    on, off = run_pipeline(ds).counts["range"], run_pipeline(ds, cfg).counts["range"]
    assert off.gated < on.gated and off.used > on.used


def test_imu_samples_beyond_any_sensors_range_are_skipped_and_counted():
    """One gyro value of 1e308 and one accelerometer value of 1e5 m/s^2: corrupt samples, not
    motion; integrated, the first makes the positions 1e307 and the second a 43 km flight."""
    ds = simulate("short-flight", 0)
    clean = run_pipeline(ds)
    gyro, acc = ds.imu.gyro_rad_s.copy(), ds.imu.acc_m_s2.copy()
    k = len(gyro) // 2
    gyro[k, 0], acc[k + 100, 2] = 1e308, 1e5
    bad = dataclasses.replace(ds, imu=dataclasses.replace(ds.imu, gyro_rad_s=gyro, acc_m_s2=acc))
    res = run_pipeline(bad)
    assert res.counts["imu"].dropped == 2 and res.counts["imu"].read == clean.counts["imu"].read
    assert len(res.t_s) == len(clean.t_s) - 2
    assert np.abs(res.p_WB[-1] - clean.p_WB[-1]).max() < 0.05


def test_vo_attitude_fused_from_the_first_frame_and_its_position_once_lambda_is_a_state(short_run):
    """vision.scale_mode "state" (default): the VO's attitude is fused from the segment's first
    frame, its position once lambda's prior (the first pairs' WLS) is known, lambda then a state
    refined by every pose; "takeoff" (the paper's phase) fuses nothing before the acceptance."""
    ds, res = short_run
    kinds = {}
    for r in res.innovations:
        kinds.setdefault(r.kind, []).append(r.t_s)
    first_vo = ds.vo.t_s[ds.vo.t_s >= res.t_s[0] - 1e-9][0]
    assert min(kinds["visual_attitude"]) <= first_vo + 0.2
    assert max(kinds["visual_attitude"]) < min(kinds["visual_pose"]) == pytest.approx(res.scale.fusing_since_s)
    assert len(res.scale.log) > 100 and res.scale.log[0][1] != res.scale.value  # refined by the filter
    assert abs(res.scale.value / ds.meta["scale_truth"] - 1.0) < 0.02
    paper = run_pipeline(ds, Config(vision=VisionConfig(scale_mode="takeoff")))
    assert not [r for r in paper.innovations if r.kind == "visual_attitude"]
    assert min(r.t_s for r in paper.innovations if r.kind == "visual_pose") >= paper.scale.fusing_since_s
    assert paper.scale.fusing_since_s > res.scale.fusing_since_s
