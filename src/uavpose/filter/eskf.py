"""15-state error-state EKF (DESIGN.md section 3; the paper's (P21)-(P33)).

The filter is the one place with state: the nominal state ``x`` and the covariance ``P`` change
only in :meth:`Eskf.predict` / :meth:`Eskf.predict_batch` and the one :meth:`Eskf.update`.
Error-state order ``[dp, dtheta, dv, dba, dbg]``, addressed by :class:`Idx`; the attitude error is
local: ``R_WB = R_hat_WB Exp(dtheta)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.stats import chi2

from . import kernel as eskf_kernel
from ..config import ImuConfig
from ..errors import FilterError, InputError
from ..geometry import quat_exp, quat_mul, quat_to_rot, skew
from .ins import Increments, InsState, ins_step


class Idx:
    """Slices of the 15-dim error state."""

    p = slice(0, 3)
    theta = slice(3, 6)
    v = slice(6, 9)
    ba = slice(9, 12)
    bg = slice(12, 15)
    N = 15


@dataclass(frozen=True)
class NominalState:
    """``p_WB`` [m], ``q_WB`` [w,x,y,z], ``v_WB`` [m/s], ``b_a`` [m/s^2], ``b_g`` [rad/s]."""

    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray

    def as_vector(self) -> np.ndarray:
        return np.concatenate([self.p_WB, self.q_WB, self.v_WB, self.b_a, self.b_g])

    @staticmethod
    def from_vector(x: np.ndarray) -> "NominalState":
        x = np.array(x, dtype=float)
        return NominalState(x[0:3], x[3:7], x[7:10], x[10:13], x[13:16])


@dataclass(frozen=True)
class Innovation:
    """One update's record, read by the report and the consistency checks."""

    kind: str
    t_s: float
    r: np.ndarray
    S: np.ndarray
    nis: float
    accepted: bool

    @property
    def dof(self) -> int:
        return len(self.r)


# ---------------------------------------------------------------- pure model functions


def error_jacobians(q_WB: np.ndarray, omega_hat: np.ndarray, f_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``F`` (15x15) and ``G`` (15x12) of DESIGN.md 3.1 (P23, P24).

    Noise order ``n = [n_a, n_ba, n_g, n_bg]``.
    """
    r = quat_to_rot(q_WB)
    f = np.zeros((15, 15))
    f[Idx.p, Idx.v] = np.eye(3)
    f[Idx.theta, Idx.theta] = -skew(omega_hat)
    f[Idx.theta, Idx.bg] = -np.eye(3)
    f[Idx.v, Idx.theta] = -r @ skew(f_hat)
    f[Idx.v, Idx.ba] = -r
    g = np.zeros((15, 12))
    g[Idx.v, 0:3] = -r
    g[Idx.ba, 3:6] = np.eye(3)
    g[Idx.theta, 6:9] = -np.eye(3)
    g[Idx.bg, 9:12] = np.eye(3)
    return f, g


def noise_psd(imu: ImuConfig) -> np.ndarray:
    """``Q_c = diag(sigma_a^2 I, sigma_ba^2 I, sigma_g^2 I, sigma_bg^2 I)`` (12x12; DESIGN.md 3.1)."""
    d = [imu.accelerometer_noise_density, imu.accelerometer_random_walk, imu.gyroscope_noise_density, imu.gyroscope_random_walk]
    return np.diag(np.repeat(np.square(d), 3))


def discretize(f: np.ndarray, g: np.ndarray, qc: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi = I + F dt + F^2 dt^2 / 2`` (P25) and trapezoidal ``Q_d`` (P26)."""
    fdt = f * dt_s
    phi = np.eye(15) + fdt + 0.5 * (fdt @ fdt)
    gqg = g @ qc @ g.T
    qd = 0.5 * (phi @ gqg @ phi.T + gqg) * dt_s
    return phi, qd


def covariance_step(p: np.ndarray, phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``P <- Phi P Phi^T + Q_d``, symmetrized (P27)."""
    out = phi @ p @ phi.T + qd
    return 0.5 * (out + out.T)


def inject(x: NominalState, dx: np.ndarray) -> NominalState:
    """Add an error estimate to the nominal state (DESIGN.md 3.3 step 4)."""
    q = quat_mul(x.q_WB, quat_exp(dx[Idx.theta]))
    return NominalState(
        x.p_WB + dx[Idx.p],
        q / np.linalg.norm(q),
        x.v_WB + dx[Idx.v],
        x.b_a + dx[Idx.ba],
        x.b_g + dx[Idx.bg],
    )


def reset_jacobian(dtheta: np.ndarray) -> np.ndarray:
    """``J = blkdiag(I, I - [dtheta x]/2, I, I, I)`` (DESIGN.md 3.3 step 5; the paper omits it)."""
    j = np.eye(15)
    j[Idx.theta, Idx.theta] = np.eye(3) - 0.5 * skew(dtheta)
    return j


def _check_sample(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (3,):
        raise InputError(f"imu.{name}: expected 3 values, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"imu.{name}: non-finite value {a.tolist()}")
    return a


# ---------------------------------------------------------------- the filter


def _markov_transition(order: int, sigma: np.ndarray, length_m: float, s_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition over ``s_m`` and stationary covariance of a Gauss-Markov block in distance.

    Order 1: ``A = exp(-s/L) I``, ``P_inf = diag(sigma^2)``. Order 2 (critically damped,
    ``e'' = -2 e'/L - e/L^2 + w``), state ``[e (k), e' (k)]``: per component
    ``A = exp(-s/L) [[1 + s/L, s], [-s/L^2, 1 - s/L]]``, ``P_inf = diag(sigma^2, sigma^2/L^2)``."""
    k = sigma.size
    a = np.exp(-s_m / length_m)
    if order == 1:
        return a * np.eye(k), np.diag(sigma**2)
    b = 1.0 / length_m
    A = np.zeros((2 * k, 2 * k))  # kron([[1 + bs, s], [-b^2 s, 1 - bs]] a, I_k), filled directly
    i = np.arange(k)
    A[i, i], A[i, k + i] = a * (1.0 + b * s_m), a * s_m
    A[k + i, i], A[k + i, k + i] = -a * b * b * s_m, a * (1.0 - b * s_m)
    return A, np.diag(np.concatenate([sigma**2, b * b * sigma**2]))


@dataclass(frozen=True)
class AugBlock:
    """An augmented error-state block: ``name``, ``kind`` ("vec" or "rot"), first index, size."""

    name: str
    kind: str
    start: int
    size: int


@dataclass
class UpdateCounts:
    accepted: int = 0
    gated: int = 0


@dataclass
class Eskf:
    """The error-state EKF. Construct with an initial nominal state, covariance and the first IMU sample."""

    x: NominalState
    P: np.ndarray
    t_s: float
    gyro_rad_s: np.ndarray
    acc_m_s2: np.ndarray
    imu: ImuConfig = field(default_factory=ImuConfig)
    gravity_m_s2: float = 9.81
    gate_probability: float = 0.999
    prev: Increments = field(default_factory=Increments.zero)
    counts: dict[str, UpdateCounts] = field(default_factory=dict)
    innovations: list[Innovation] = field(default_factory=list)
    imu_gaps: int = 0
    aug: list[AugBlock] = field(default_factory=list, init=False)  # states after the 15 core ones (Eskf.augment)
    aug_x: dict[str, np.ndarray] = field(default_factory=dict, init=False)  # their nominal values (3x3 for "rot")

    def __post_init__(self) -> None:
        check_unit_quaternion(self.x.q_WB, "state.q_WB")
        self.P = np.array(self.P, dtype=float)
        if self.P.shape != (15, 15) or not np.isfinite(self.P).all():
            raise FilterError("state.P: expected a finite 15x15 covariance")
        self.gyro_rad_s = _check_sample("gyro_rad_s", self.gyro_rad_s)
        self.acc_m_s2 = _check_sample("acc_m_s2", self.acc_m_s2)
        self._g_W = np.array([0.0, 0.0, -self.gravity_m_s2])
        self._gqg_diag = np.zeros(15)
        self._gqg_diag[Idx.theta] = self.imu.gyroscope_noise_density**2
        self._gqg_diag[Idx.v] = self.imu.accelerometer_noise_density**2
        self._gqg_diag[Idx.ba] = self.imu.accelerometer_random_walk**2
        self._gqg_diag[Idx.bg] = self.imu.gyroscope_random_walk**2
        self._max_gap_s = self.imu.max_gap_periods / self.imu.rate_hz
        self._gate_cache: dict[int, float] = {}
        self._aug_q = np.zeros(0)  # random-walk PSD per augmented component (per second)
        self._aug_markov: dict[str, tuple[int, np.ndarray, float, bool]] = {}  # name -> (order, sigma, length_m, horizontal)
        self._aug_path: dict[str, float] = {}  # name -> PSD of l for the path-scale blocks [psi (3), l]
        self._aug_frame: dict[str, np.ndarray] = {}  # name -> k x k frame of a Gauss-Markov block's noise

    # ------------------------------------------------------------ augmented states

    @property
    def n_aug(self) -> int:
        return self.P.shape[0] - Idx.N

    def aug_slice(self, name: str) -> slice:
        for b in self.aug:
            if b.name == name:
                return slice(b.start, b.start + b.size)
        raise KeyError(name)

    def augment(self, name: str, kind: str, value: np.ndarray, J: np.ndarray, P_own: np.ndarray, q_psd: float | np.ndarray = 0.0,
                markov: tuple[np.ndarray, float] | None = None, markov_order: int = 1, path_scale: bool = False,
                markov_horizontal: bool = False) -> None:
        """Append a block ``e = J dx + w`` (``w`` independent, covariance ``P_own``) to the error
        state: ``P <- [[P, P J^T], [J P, J P J^T + P_own]]``. ``kind`` "vec" (added on injection)
        or "rot" (a 3x3 rotation, ``R <- R Exp(e)``). It then follows a random walk of PSD ``q_psd``
        per component (0: a constant), or with ``markov = (sigma, length_m)`` a first-order
        Gauss-Markov process in the distance the body travels: over a distance s the block decays
        by ``a = exp(-s / length_m)`` and gains ``sigma^2 (1 - a^2)`` of variance (a VO error that
        grows as the camera moves and holds while it hovers). ``markov_order=2``: the critically
        damped second-order process (smooth, as a VO's drift), the block ``[e, de/ds]`` of twice
        the size of ``sigma``. ``markov_horizontal=True``: in the horizontal distance (W's x-y)
        instead, a process that grows with forward travel only. ``path_scale=True``: a block
        ``[psi (3), l]`` where ``l`` is a relative error of every step of the path (a VO's scale
        drift: a random walk of PSD ``q_psd``) and ``psi`` the displacement error it has built up,
        ``psi <- psi + l dp`` over each step ``dp`` of the body in W (``p' = sum (1 + l_k) dp_k``:
        the scale of each increment, not of the whole path)."""
        if any(b.name == name for b in self.aug):
            raise FilterError(f"state.{name}: already in the state")
        value = np.array(value, dtype=float)
        size = 3 if kind == "rot" else value.size
        J = np.atleast_2d(np.asarray(J, dtype=float))
        P_own = np.atleast_2d(np.asarray(P_own, dtype=float))
        n = self.P.shape[0]
        if J.shape != (size, n) or P_own.shape != (size, size) or not (np.isfinite(J).all() and np.isfinite(P_own).all()):
            raise FilterError(f"state.{name}: J {J.shape} and P_own {P_own.shape} do not fit a {n}-state filter")
        gm = None
        if markov is not None:
            sigma = np.atleast_1d(np.asarray(markov[0], dtype=float))
            k = size // markov_order if markov_order in (1, 2) else 0
            if k == 0 or k * markov_order != size or sigma.size not in (1, k) or not float(markov[1]) > 0.0:
                raise FilterError(f"state.{name}: a Gauss-Markov block of order {markov_order} needs {markov_order} x {sigma.size} "
                                  f"values and a positive length, got {size} values")
            gm = (markov_order, np.broadcast_to(sigma, (k,)).copy(), float(markov[1]), bool(markov_horizontal))
        if path_scale and (size != 4 or kind != "vec" or markov is not None or np.size(q_psd) != 1):
            raise FilterError(f"state.{name}: a path-scale block is a vector [psi (3), l] with one PSD, got {size} values")
        PJ = self.P @ J.T
        P = np.block([[self.P, PJ], [PJ.T, J @ PJ + P_own]])
        self.P = 0.5 * (P + P.T)
        self.aug.append(AugBlock(name, kind, n, size))
        self.aug_x[name] = value
        q = np.broadcast_to(np.asarray(q_psd, dtype=float), (size,)).copy()
        if path_scale:
            q[:] = 0.0  # its noise is added in _advance_augmented, after the transition
            self._aug_path[name] = float(np.asarray(q_psd, dtype=float).ravel()[0])
        self._aug_q = np.concatenate([self._aug_q, q])
        if gm is not None:
            self._aug_markov[name] = gm

    def set_markov_frame(self, name: str, M: np.ndarray) -> None:
        """The Gauss-Markov block ``name`` (k components per order, M k x k) is driven along the axes of
        the rotation ``M`` from now on: ``sigma`` is per axis of M, the state in the block's own
        frame (a VO's error made along the camera's axes, kept in the map's). Its transition
        commutes with M, so only the noise turns: ``Q <- M Q M^T``. M may also shape the noise
        (columns of other lengths than one, or zero)."""
        M = np.asarray(M, dtype=float)
        if name not in self._aug_markov or M.shape != (self._aug_markov[name][1].size,) * 2:
            raise FilterError(f"state.{name}: no Gauss-Markov block that a {M.shape} noise frame fits")
        self._aug_frame[name] = M

    def drop_augmented(self) -> None:
        """Marginalize every augmented state out (a new VO map: DESIGN.md 7)."""
        self.P = self.P[:Idx.N, :Idx.N].copy()
        self.aug, self.aug_x, self._aug_q = [], {}, np.zeros(0)
        self._aug_markov, self._aug_path, self._aug_frame = {}, {}, {}

    def _advance_augmented(self, P: np.ndarray, dt_s: float, dist_m: float, disp_W: np.ndarray | None = None,
                           dist_h_m: float = 0.0) -> np.ndarray:
        """The augmented states over ``dt_s`` seconds, ``dist_m`` metres travelled (``dist_h_m`` of
        them horizontally) and the body's displacement ``disp_W``: random walks gain ``q dt``; a
        Gauss-Markov block moves by its transition ``A(s)`` (nominal and covariance) and gains
        ``P_inf - A P_inf A^T`` (exact for a stationary process; composes over batches); a
        path-scale block moves by ``psi <- psi + l dp`` and gains the integrated walk's
        ``q [[dp dp^T dt/3, dp dt/2], [., dt]]``.
        ``P``'s core-augmented block has been propagated by the core Phi."""
        n = Idx.N
        P[n:, n:] += np.diag(self._aug_q) * dt_s
        markov = {k: m for k, m in self._aug_markov.items() if (dist_h_m if m[3] else dist_m) > 0.0}
        if not markov and not self._aug_path:
            return P
        A = np.eye(self.n_aug)
        Q = np.zeros((self.n_aug, self.n_aug))
        for b in self.aug:
            sl = slice(b.start - n, b.start - n + b.size)
            if b.name in markov:
                order, sigma, length, horizontal = markov[b.name]
                Ab, Pinf = _markov_transition(order, sigma, length, dist_h_m if horizontal else dist_m)
                Qb = Pinf - Ab @ Pinf @ Ab.T
                if b.name in self._aug_frame:  # noise along the axes of a frame M: Q <- K Q K^T, K = diag(M, .., M)
                    M = self._aug_frame[b.name]
                    k = len(M)
                    for r in range(order):
                        for c in range(order):
                            Qb[k * r:k * r + k, k * c:k * c + k] = M @ Qb[k * r:k * r + k, k * c:k * c + k] @ M.T
                Q[sl, sl] = Qb
            elif b.name in self._aug_path:
                d = np.zeros(3) if disp_W is None else np.asarray(disp_W, dtype=float)
                q = self._aug_path[b.name] * dt_s
                Ab = np.eye(4)
                Ab[:3, 3] = d
                Q[sl, sl] = q * np.block([[np.outer(d, d) / 3.0, d[:, None] / 2.0], [d[None, :] / 2.0, np.ones((1, 1))]])
            else:
                continue
            A[sl, sl] = Ab
            self.aug_x[b.name] = Ab @ self.aug_x[b.name]
        P[:, n:] = P[:, n:] @ A.T
        P[n:, :] = A @ P[n:, :]
        P[n:, n:] += Q
        return P

    # ------------------------------------------------------------ prediction

    def predict(self, t_s: float, gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray) -> None:
        """One IMU step to the sample at ``t_s`` (the reference path; DESIGN.md 3.2 and 4)."""
        gyro = _check_sample("gyro_rad_s", gyro_rad_s)
        acc = _check_sample("acc_m_s2", acc_m_s2)
        dt = float(t_s) - self.t_s
        if not dt > 0.0:
            raise InputError(f"imu: time step must be positive at t={t_s!r} s (dt={dt!r} s)")
        if dt > self._max_gap_s:
            self.imu_gaps += 1
        x = self.x
        w0, w1 = self.gyro_rad_s - x.b_g, gyro - x.b_g
        f0, f1 = self.acc_m_s2 - x.b_a, acc - x.b_a
        ins, prev = ins_step(InsState(x.p_WB, x.q_WB, x.v_WB), self.prev, w0, f0, w1, f1, dt, self._g_W)
        f_mat, g_mat = error_jacobians(x.q_WB, 0.5 * (w0 + w1), 0.5 * (f0 + f1))
        phi, qd = discretize(f_mat, g_mat, noise_psd(self.imu), dt)
        if self.n_aug:
            P = self.P.copy()
            P[:Idx.N, :] = phi @ P[:Idx.N, :]
            P[:, :Idx.N] = P[:, :Idx.N] @ phi.T
            P[:Idx.N, :Idx.N] += qd
            step = ins.p_WB - x.p_WB
            P = self._advance_augmented(P, dt, float(np.linalg.norm(step)), step, float(np.linalg.norm(step[:2])))
            self.P = 0.5 * (P + P.T)
        else:
            self.P = covariance_step(self.P, phi, qd)
        self.x = NominalState(ins.p_WB, ins.q_WB, ins.v_WB, x.b_a, x.b_g)
        self.prev = prev
        self.t_s, self.gyro_rad_s, self.acc_m_s2 = float(t_s), gyro, acc

    def predict_batch(self, t_s: np.ndarray, gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray) -> dict[str, np.ndarray]:
        """Predict through a sequence of samples with the compiled kernel; same result as repeated
        :meth:`predict` (tests: 1e-12). Returns per-sample ``p, q, v, P_diag``.

        Inputs must be validated (finite, increasing after ``self.t_s``) by the caller's stream;
        this is checked here too, before anything changes.
        """
        t_s = np.ascontiguousarray(t_s, dtype=float)
        gyro = np.ascontiguousarray(gyro_rad_s, dtype=float)
        acc = np.ascontiguousarray(acc_m_s2, dtype=float)
        if len(t_s) == 0:
            return {"p": np.empty((0, 3)), "q": np.empty((0, 4)), "v": np.empty((0, 3)), "P_diag": np.empty((0, 15))}
        for name, a in (("t_s", t_s), ("gyro_rad_s", gyro), ("acc_m_s2", acc)):
            bad = ~np.isfinite(a)
            if bad.any():
                raise InputError(f"imu.{name}: non-finite value in sample {int(np.argwhere(bad)[0][0])} of the batch")
        dts = np.diff(np.concatenate([[self.t_s], t_s]))
        if (dts <= 0).any():
            k = int(np.argmax(dts <= 0))
            raise InputError(f"imu: time step must be positive at t={t_s[k]!r} s")
        n_core = Idx.N
        P_ca = self.P[:n_core, n_core:] if self.n_aug else np.zeros((n_core, 1))
        out = eskf_kernel.propagate(
            self.x.as_vector(), self.P[:n_core, :n_core], self.prev.dtheta, self.prev.dv, self.t_s, self.gyro_rad_s,
            self.acc_m_s2, t_s, gyro, acc, self._g_W, self._gqg_diag, np.ascontiguousarray(P_ca),
        )
        xv, P_cc, dth, dv, p_out, q_out, v_out, pd_out, P_ca = out
        if self.n_aug:
            P = self.P.copy()
            P[:n_core, :n_core] = P_cc
            P[:n_core, n_core:] = P_ca
            P[n_core:, :n_core] = P_ca.T
            steps = np.diff(np.vstack([self.x.p_WB, p_out]), axis=0)
            dist, dist_h = float(np.sum(np.linalg.norm(steps, axis=1))), float(np.sum(np.linalg.norm(steps[:, :2], axis=1)))
            self.P = self._advance_augmented(P, float(t_s[-1] - self.t_s), dist, p_out[-1] - self.x.p_WB, dist_h)
        else:
            self.P = P_cc
        self.x = NominalState.from_vector(xv)
        self.prev = Increments(dth, dv)
        self.imu_gaps += int((dts > self._max_gap_s).sum())
        self.t_s, self.gyro_rad_s, self.acc_m_s2 = float(t_s[-1]), gyro[-1].copy(), acc[-1].copy()
        return {"p": p_out, "q": q_out, "v": v_out, "P_diag": pd_out}

    def predict_to(self, t_s: float, next_t_s: float, next_gyro: np.ndarray, next_acc: np.ndarray) -> None:
        """Propagate to ``t_s`` inside the current IMU interval, the sample interpolated linearly
        between the last one and the next (DESIGN.md section 8)."""
        if t_s <= self.t_s:
            return
        a = (t_s - self.t_s) / (next_t_s - self.t_s)
        gyro = (1 - a) * self.gyro_rad_s + a * np.asarray(next_gyro)
        acc = (1 - a) * self.acc_m_s2 + a * np.asarray(next_acc)
        self.predict_batch(np.array([t_s]), gyro[None, :], acc[None, :])

    # ------------------------------------------------------------ the one update

    def gate(self, dof: int) -> float:
        if dof not in self._gate_cache:
            self._gate_cache[dof] = float(chi2.ppf(self.gate_probability, dof))
        return self._gate_cache[dof]

    def update(self, r: np.ndarray, H: np.ndarray, R: np.ndarray, kind: str, gate: bool = True) -> Innovation:
        """Gate, Joseph-form update, inject, reset (DESIGN.md 3.3; P31-P33).

        Refuses non-finite inputs or a non-positive-definite ``S`` with :class:`FilterError`
        before anything in the state changes.
        """
        r = np.atleast_1d(np.asarray(r, dtype=float))
        H = np.atleast_2d(np.asarray(H, dtype=float))
        R = np.atleast_2d(np.asarray(R, dtype=float))
        m = len(r)
        n = self.P.shape[0]
        if H.shape == (m, Idx.N) and n > Idx.N:  # a model of the core states only
            H = np.hstack([H, np.zeros((m, n - Idx.N))])
        if H.shape != (m, n) or R.shape != (m, m):
            raise FilterError(f"{kind}: shapes r {r.shape}, H {H.shape}, R {R.shape} do not fit")
        for name, a in (("r", r), ("H", H), ("R", R)):
            if not np.isfinite(a).all():
                raise FilterError(f"{kind}: non-finite {name}")
        ph = self.P @ H.T
        S = H @ ph + R
        S = 0.5 * (S + S.T)
        try:
            cho = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            raise FilterError(f"{kind}: innovation covariance S is not positive definite") from None
        nis = float(r @ scipy.linalg.cho_solve(cho, r, check_finite=False))
        counts = self.counts.setdefault(kind, UpdateCounts())
        if gate and nis > self.gate(m):
            counts.gated += 1
            rec = Innovation(kind, self.t_s, r, S, nis, False)
            self.innovations.append(rec)
            return rec
        K = scipy.linalg.cho_solve(cho, ph.T, check_finite=False).T
        dx = K @ r
        ikh = np.eye(n) - K @ H
        P = ikh @ self.P @ ikh.T + K @ R @ K.T
        J = scipy.linalg.block_diag(reset_jacobian(dx[Idx.theta]), np.eye(n - Idx.N))
        for b in self.aug:
            if b.kind == "rot":
                sl = slice(b.start, b.start + 3)
                J[sl, sl] = np.eye(3) - 0.5 * skew(dx[sl])
        P = J @ P @ J.T
        P = 0.5 * (P + P.T)
        if not np.isfinite(P).all() or (np.diag(P) <= 0).any():
            raise FilterError(f"{kind}: update produced an invalid covariance")
        self.x = inject(self.x, dx[:Idx.N])
        for b in self.aug:
            e = dx[b.start:b.start + b.size]
            if b.kind == "rot":
                self.aug_x[b.name] = self.aug_x[b.name] @ quat_to_rot(quat_exp(e))
            else:
                self.aug_x[b.name] = self.aug_x[b.name] + e.reshape(self.aug_x[b.name].shape)
        self.P = P
        counts.accepted += 1
        rec = Innovation(kind, self.t_s, r, S, nis, True)
        self.innovations.append(rec)
        return rec


def check_unit_quaternion(q: np.ndarray, name: str, tol: float = 1e-6) -> np.ndarray:
    """A finite unit quaternion, else :class:`InputError` naming ``name``."""
    q = np.asarray(q, dtype=float)
    if q.shape != (4,) or not np.isfinite(q).all():
        raise InputError(f"{name}: expected 4 finite values [w, x, y, z], got {q.tolist()}")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        raise InputError(f"{name}: quaternion is not unit (norm {n:.9f})")
    return q
