"""Propagation of the 15-state core (DESIGN.md section 3.1-3.2): F, G and Phi against numeric
derivatives of one mechanization step on the manifold, and the discretized noise."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.config import ImuConfig
from uavpose.filter.ins import Increments, InsState, ins_step
from uavpose.filter.propagation import discretize, error_jacobians, noise_psd
from uavpose.filter.state import Idx, NominalState, inject
from uavpose.geometry import quat_to_rot

from .filter_helpers import F0, F1, G_W, SEED, W0, W1, error_of, random_state


def _one_step(s: NominalState, dt: float, n: np.ndarray | None = None) -> NominalState:
    """One mechanization step of a state with its own biases, under noise ``n = [n_a, n_ba, n_g, n_bg]``
    held over the step: ``omega = omega_m - b_g - n_g``, ``b <- b + n_b dt``."""
    n = np.zeros(12) if n is None else n
    na, nba, ng, nbg = n[0:3], n[3:6], n[6:9], n[9:12]
    ins, _ = ins_step(InsState(s.p_WB, s.q_WB, s.v_WB), Increments.zero(), W0 - s.b_g - ng, F0 - s.b_a - na,
                      W1 - s.b_g - ng, F1 - s.b_a - na, dt, G_W)
    return NominalState(ins.p_WB, ins.q_WB, ins.v_WB, s.b_a + nba * dt, s.b_g + nbg * dt)


def _central_difference(step, n: int, eps: float = 1e-6) -> np.ndarray:
    """Jacobian of ``e -> error(step(e), step(0))`` for an n-vector ``e``, by central differences."""
    xn = step(np.zeros(n))
    j = np.empty((15, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = eps
        j[:, i] = (error_of(step(e), xn) - error_of(step(-e), xn)) / (2 * eps)
    return j


def _numeric_phi(x: NominalState, dt: float) -> np.ndarray:
    """Jacobian of the one-step error map dx -> error(step(inject(x, dx)), step(x))."""
    return _central_difference(lambda e: _one_step(inject(x, e), dt), 15)


def _numeric_g(x: NominalState, dt: float) -> np.ndarray:
    """Jacobian of the one-step state in the noise n (held over the step)."""
    return _central_difference(lambda e: _one_step(x, dt, e), 12)


def _filter_matrices(x: NominalState, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f, g = error_jacobians(x.q_WB, 0.5 * (W0 + W1) - x.b_g, 0.5 * (F0 + F1) - x.b_a)
    phi, _ = discretize(f, g, noise_psd(ImuConfig()), dt)
    return f, g, phi


@pytest.mark.parametrize("dt", [0.01, 0.005, 0.0025])
def test_phi_matches_numeric_one_step_jacobian(dt: float) -> None:
    """Phi of (P25) vs the numeric Jacobian of one mechanization step on the manifold.

    Measured (these rates and forces): the velocity rows differ by 4.49 dt^2 (F uses the attitude
    at the start of the step, DESIGN.md 3.2; the attitude turns by omega dt within it), the other
    rows by at most ~45 dt^3. A wrong sign or block in F would show at first order (~|F_ij| dt)."""
    x = random_state(np.random.default_rng(SEED))
    f, _, phi = _filter_matrices(x, dt)
    jn = _numeric_phi(x, dt)
    w_hat, f_hat = np.linalg.norm(0.5 * (W0 + W1) - x.b_g), np.linalg.norm(0.5 * (F0 + F1) - x.b_a)
    d = np.abs(jn - phi)
    assert d[Idx.v].max() < 0.6 * w_hat * f_hat * dt**2  # 0.6 ~ 1.2 x measured/(|w||f|)
    rows = np.r_[0:6, 9:15]
    assert d[rows].max() < 60.0 * dt**3
    # the first-order part alone is right too, and the test does see a wrong block
    assert np.abs(jn - np.eye(15) - f * dt).max() < 0.6 * w_hat * f_hat * dt**2
    bad = f.copy()
    bad[Idx.v, Idx.theta] *= -1.0
    phi_bad, _ = discretize(bad, np.zeros((15, 12)), np.zeros((12, 12)), dt)
    assert np.abs(jn - phi_bad).max() > 10 * d.max()


def test_phi_error_is_second_order_in_dt() -> None:
    x = random_state(np.random.default_rng(SEED + 1))
    errs = [np.abs(_numeric_phi(x, dt) - _filter_matrices(x, dt)[2]).max() for dt in (0.008, 0.004)]
    assert 3.6 < errs[0] / errs[1] < 4.4


@pytest.mark.parametrize("dt", [0.01, 0.005])
def test_g_matches_numeric_noise_response(dt: float) -> None:
    """Noise held over one step changes the error by G n dt (to O(dt^2); measured 4.0 dt^2)."""
    x = random_state(np.random.default_rng(SEED))
    _, g, _ = _filter_matrices(x, dt)
    gn = _numeric_g(x, dt)
    assert np.abs(gn - g * dt).max() < 5.0 * dt**2
    # the signs matter: -I for n_g on dtheta, -R for n_a on dv (DESIGN.md 3.1)
    assert np.abs(gn[Idx.theta, 6:9] + np.eye(3) * dt).max() < 5.0 * dt**2
    assert np.abs(gn[Idx.v, 0:3] + quat_to_rot(x.q_WB) * dt).max() < 5.0 * dt**2


def test_discretized_noise_is_symmetric_psd_and_first_order() -> None:
    x = random_state(np.random.default_rng(SEED))
    f, g = error_jacobians(x.q_WB, W0, F0)
    qc = noise_psd(ImuConfig())
    for dt in (0.005, 0.05):
        _, qd = discretize(f, g, qc, dt)
        np.testing.assert_allclose(qd, qd.T, rtol=0, atol=1e-20)
        assert np.linalg.eigvalsh(qd).min() > -1e-18
        ref = g @ qc @ g.T * dt
        assert np.abs(qd - ref).max() < 2.0 * dt * np.abs(f).max() * np.abs(ref).max()
