"""Faults in the VO on the paper's simulated flight: a jump of its map is rejected and fusion
resumes (T_WV anchored again), a dropout costs no more than the filter says, and neither leaves
the VO rejected for the rest of the flight."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uavpose.app.demo import DemoConfig
from uavpose.dataset import Dataset
from uavpose.pipeline import run_pipeline
from uavpose.sim.scenarios import simulate

T_FAULT_S = 60.0  # in the cruise, long after the scale is accepted


def _position_error(ds: Dataset, res) -> np.ndarray:
    truth = np.column_stack([np.interp(res.t_s, ds.truth.t_s, ds.truth.p_WB[:, i]) for i in range(3)])
    return np.linalg.norm((res.p_WB - truth)[:, :2], axis=1)


def _vo_updates(res) -> tuple[np.ndarray, np.ndarray]:
    recs = [r for r in res.innovations if r.kind == "visual_pose"]
    return np.array([r.t_s for r in recs]), np.array([r.accepted for r in recs])


def _with_jump(ds: Dataset, jump_m: float) -> Dataset:
    """Every VO pose from T_FAULT_S on moved by ``jump_m`` along V's x (in metres in W)."""
    vo = ds.vo
    p = vo.p_VC.copy()
    p[vo.t_s >= T_FAULT_S, 0] += jump_m / ds.meta["scale_truth"]
    return dataclasses.replace(ds, vo=dataclasses.replace(vo, p_VC=p))


def _without(ds: Dataset, t0: float, t1: float) -> Dataset:
    vo, keep = ds.vo, ~((ds.vo.t_s >= t0) & (ds.vo.t_s < t1))
    return dataclasses.replace(ds, vo=dataclasses.replace(
        vo, t_s=vo.t_s[keep], p_VC=vo.p_VC[keep], q_VC=vo.q_VC[keep], segment=vo.segment[keep],
        t_arrival_s=None if vo.t_arrival_s is None else vo.t_arrival_s[keep]))


def _flight(seed: int):
    """The demo's flight and its undisturbed run."""
    cfg = DemoConfig()
    ds = simulate(cfg.scenario, seed, cfg.sim)
    return cfg, ds, run_pipeline(ds, cfg.estimator)


def _check_jump(cfg: DemoConfig, ds: Dataset, clean, jump_m: float) -> None:
    res = run_pipeline(_with_jump(ds, jump_m), cfg.estimator)
    t, ok = _vo_updates(res)
    after = t >= T_FAULT_S
    assert not ok[after][:5].any(), "the jumped poses are gated at first"
    resumed = t[after & ok][0]
    assert resumed - T_FAULT_S <= 5.0
    assert len(res.vo_resets) == 1 and T_FAULT_S < res.vo_resets[0] <= resumed
    assert ok[t >= resumed + 1.0].mean() > 0.95  # fused again for the rest of the flight
    err, err_clean = _position_error(ds, res), _position_error(ds, clean)
    assert err.max() < 3.0 * err_clean.max() + 1.0  # never the jump itself
    late = res.t_s > resumed + 10.0
    assert np.sqrt(np.mean(err[late] ** 2)) < 1.5 * np.sqrt(np.mean(err_clean[late] ** 2)) + 0.3


@pytest.mark.slow
def test_a_20_m_jump_of_the_vo_map_is_rejected_and_fusion_resumes_within_5_s():
    _check_jump(*_flight(0), 20.0)


def _check_dropout(cfg: DemoConfig, ds: Dataset, clean) -> None:
    res = run_pipeline(_without(ds, T_FAULT_S, T_FAULT_S + 5.0), cfg.estimator)
    assert res.vo_resets == ()
    err, err_clean = _position_error(ds, res), _position_error(ds, clean)
    gap = (res.t_s >= T_FAULT_S) & (res.t_s < T_FAULT_S + 5.0)
    sigma_h = np.hypot(res.sigma[:, 0], res.sigma[:, 1])
    # against the run's own error before the dropout, which the filter's covariance also carries
    assert np.all(err[gap] - err_clean[gap] <= 3.0 * sigma_h[gap])
    back = (res.t_s >= T_FAULT_S + 15.0) & (res.t_s < T_FAULT_S + 25.0)
    assert np.sqrt(np.mean(err[back] ** 2)) <= 1.2 * np.sqrt(np.mean(err_clean[back] ** 2)) + 0.05


@pytest.mark.slow
def test_a_5_s_vo_dropout_stays_within_3_sigma_and_recovers_within_10_s():
    _check_dropout(*_flight(0))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(10))
def test_faults_on_ten_seeds(seed):
    flight = _flight(seed)
    _check_jump(*flight, 20.0)
    _check_dropout(*flight)
