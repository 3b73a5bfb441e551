"""15-state error-state EKF (docs/design.md section 3; the paper's (P21)-(P33)).

The filter is the one place with state: the nominal state ``x`` and the covariance ``P`` change
only in :meth:`Eskf.predict` / :meth:`Eskf.predict_batch` and the one :meth:`Eskf.update`.
Error-state order ``[dp, dtheta, dv, dba, dbg]``, addressed by :class:`Idx`; the attitude error is
local: ``R_WB = R_hat_WB Exp(dtheta)``. States after the 15 core ones are the blocks of
:mod:`uavpose.filter.augmented`. The core's state is in :mod:`uavpose.filter.state`, its
propagation in :mod:`uavpose.filter.propagation` (names re-exported here).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import gammaincinv  # chi2.ppf's own formula; importing scipy.stats takes 0.8 s

from . import kernel as eskf_kernel
from . import update as kf_update
from ..config import ImuConfig
from ..errors import FilterError, InputError
from .augmented import (
    AugBlock,
    Process,
    Travel,
    advance_blocks,
    clone_covariance,
    drop_blocks,
    reclone_covariance,
    inject_blocks,
    new_block,
    with_noise_frame,
)
from .history import History
from .ins import Increments, InsState, ins_step
from .propagation import core_step, covariance_step, discretize, error_jacobians, noise_diagonal, noise_psd
from .state import Idx, NominalState, check_unit_quaternion, inject, reset_jacobian

__all__ = [
    "AugBlock", "Eskf", "Idx", "Innovation", "NominalState", "check_unit_quaternion", "update_counts",
    "covariance_step", "discretize", "error_jacobians", "inject", "noise_psd", "reset_jacobian",
]


@dataclass(frozen=True, slots=True)
class Innovation:
    """One update's record, read by the report and the consistency checks. ``S`` is in the record
    :meth:`Eskf.update` returns; the filter's history (``Eskf.innovations``) keeps its records
    without it (None): the 6x6 of every visual pose was most of a long run's memory."""

    kind: str
    t_s: float
    r: np.ndarray
    S: np.ndarray | None
    nis: float
    accepted: bool

    @property
    def dof(self) -> int:
        return len(self.r)


def update_counts(innovations) -> dict[str, dict[str, int]]:
    """Per update type, in the order they first occur: ``{"accepted": n, "gated": m}``, counted
    from the innovation records (the one bookkeeping of the updates)."""
    out: dict[str, dict[str, int]] = {}
    for rec in innovations:
        c = out.setdefault(rec.kind, {"accepted": 0, "gated": 0})
        c["accepted" if rec.accepted else "gated"] += 1
    return out


_REFUSALS = {
    kf_update.NOT_POSITIVE_DEFINITE: "innovation covariance S is not positive definite",
    kf_update.INVALID_COVARIANCE: "update produced an invalid covariance",
    kf_update.NON_FINITE_RESIDUAL: "non-finite r",
    kf_update.NON_FINITE_H: "non-finite H",
    kf_update.NON_FINITE_R: "non-finite R",
}


def _check_sample(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (3,):
        raise InputError(f"imu.{name}: expected 3 values, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"imu.{name}: non-finite value {a.tolist()}")
    return a


_BATCH_FIELDS = ("t_s", "gyro_rad_s", "acc_m_s2")


def _is_float_array(a: object, ndim: int) -> bool:
    return type(a) is np.ndarray and a.dtype == np.float64 and a.ndim == ndim


def _check_batch(t_s: np.ndarray, gyro: np.ndarray, acc: np.ndarray, t_last_s: float, max_gap_s: float) -> int:
    """Finite samples after ``t_last_s``, increasing, else :class:`InputError`; returns how many
    steps are longer than ``max_gap_s`` (compiled: :func:`uavpose.filter.kernel.check_batch`)."""
    code, k, gaps = eskf_kernel.check_batch(t_last_s, t_s, gyro, acc, max_gap_s)
    if code == 4:
        raise InputError(f"imu: time step must be positive at t={t_s[k]!r} s")
    if code:
        raise InputError(f"imu.{_BATCH_FIELDS[code - 1]}: non-finite value in sample {k} of the batch")
    return gaps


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
    innovations: History[Innovation] = field(default_factory=History)  # every update's record, in order
    imu_gaps: int = 0
    covariance_repairs: int = 0  # predictions whose covariance was repaired (:meth:`_healthy`)
    aug: list[AugBlock] = field(default_factory=list, init=False)  # states after the 15 core ones (Eskf.add_block)
    aug_x: dict[str, np.ndarray] = field(default_factory=dict, init=False)  # their nominal values (3x3 for "rot")
    reference_update: bool = field(default=False, init=False)  # update by the numpy reference (benchmarks, tests)

    def __post_init__(self) -> None:
        check_unit_quaternion(self.x.q_WB, "state.q_WB")
        self.P = np.array(self.P, dtype=float)
        if self.P.shape != (15, 15) or not np.isfinite(self.P).all():
            raise FilterError("state.P: expected a finite 15x15 covariance")
        self.gyro_rad_s = _check_sample("gyro_rad_s", self.gyro_rad_s)
        self.acc_m_s2 = _check_sample("acc_m_s2", self.acc_m_s2)
        self._g_W = np.array([0.0, 0.0, -self.gravity_m_s2])
        self._gqg_diag = noise_diagonal(self.imu)
        self._max_gap_s = self.imu.max_gap_periods / self.imu.rate_hz
        self._gate_cache: dict[int, float] = {}
        self._no_aug = np.zeros((Idx.N, 1))  # the kernel's P_ca without augmented states
        self._layout: tuple[dict[str, slice], np.ndarray] | None = None  # the blocks' slices and rotation starts

    # ------------------------------------------------------------ augmented states

    @property
    def n_aug(self) -> int:
        return self.P.shape[0] - Idx.N

    def aug_slice(self, name: str) -> slice:
        """The columns of block ``name`` in the error state (KeyError when it is none)."""
        return self._block_layout()[0][name]

    def _block_layout(self) -> tuple[dict[str, slice], np.ndarray]:
        """Each block's slice by name and the rotation errors' first indices (the core's dtheta, each
        "rot" block), rebuilt after a block is added or dropped."""
        if self._layout is None or len(self._layout[0]) != len(self.aug):
            rot = (Idx.theta.start,) + tuple(b.start for b in self.aug if b.kind == "rot")
            self._layout = ({b.name: slice(b.start, b.start + b.size) for b in self.aug}, np.array(rot, dtype=np.int64))
        return self._layout

    def add_block(self, name: str, kind: str, value: np.ndarray, J: np.ndarray, P_own: np.ndarray, process: Process) -> None:
        """Append a block ``e = J dx + w`` (``w`` independent, covariance ``P_own``) to the error
        state, ``P <- [[P, P J^T], [J P, J P J^T + P_own]]``, that follows ``process`` from now on.
        ``kind`` "vec" (added on injection) or "rot" (a 3x3 rotation, ``R <- R Exp(e)``); see
        :mod:`uavpose.filter.augmented`. Refused with :class:`FilterError` before anything changes."""
        block, value, J, P_own = new_block(name, kind, value, J, P_own, process, self.aug, self.P.shape[0])
        self.P = clone_covariance(self.P, J, P_own)
        self.aug.append(block)
        self.aug_x[name] = value
        self._layout = None

    def set_markov_frame(self, name: str, M: np.ndarray) -> None:
        """The Gauss-Markov block ``name`` is driven along the axes of ``M`` from now on (its noise
        ``Q <- M Q M^T``; :func:`uavpose.filter.augmented.with_noise_frame`)."""
        for i, b in enumerate(self.aug):
            if b.name == name:
                self.aug[i] = with_noise_frame(b, M)
                return
        raise FilterError(f"state.{name}: no Gauss-Markov block that a {np.shape(M)} noise frame fits")

    def reclone_block(self, name: str, value: np.ndarray, J: np.ndarray, P_own: np.ndarray) -> None:
        """Set the vector block ``name`` anew, ``e = J dx + w`` (a reset of that state, as a jump
        of the VO's map needs: the block is cloned again from the rest of the state)."""
        sl = self.aug_slice(name)
        value, J, P_own = (np.asarray(a, float) for a in (value, J, P_own))
        k = sl.stop - sl.start
        if value.shape != self.aug_x[name].shape or J.shape != (k, self.P.shape[0]) or P_own.shape != (k, k):
            raise FilterError(f"state.{name}: a {k}-vector block needs a ({k}, {self.P.shape[0]}) J and a ({k}, {k}) P_own")
        P = reclone_covariance(self.P, sl, J, P_own)
        if not np.isfinite(P).all() or (np.diag(P) <= 0).any():
            raise FilterError(f"state.{name}: cloning it again gave an invalid covariance")
        self.P = P
        self.aug_x[name] = value

    def drop_augmented(self) -> None:
        """Marginalize every augmented state out (a new VO map: docs/design.md 7)."""
        self.P = drop_blocks(self.P)
        self.aug, self.aug_x = [], {}
        self._layout = None

    def _advance_blocks(self, P: np.ndarray, travel: Travel) -> np.ndarray:
        P, values = advance_blocks(self.aug, self.aug_x, P, travel, compiled=not self.reference_update,
                                   in_place=True)  # P: a fresh copy on both paths (with_core_blocks, core_step)
        self.aug_x.update(values)
        return P

    # ------------------------------------------------------------ prediction

    def predict(self, t_s: float, gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray) -> None:
        """One IMU step to the sample at ``t_s`` (the reference path; docs/design.md 3.2 and 4)."""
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
            step = ins.p_WB - x.p_WB
            travel = Travel(dt, float(np.linalg.norm(step)), float(np.linalg.norm(step[:2])), step)
            P = self._advance_blocks(core_step(self.P, phi, qd), travel)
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
        gaps = _check_batch(t_s, gyro, acc, self.t_s, self._max_gap_s)
        n_core = Idx.N
        aug = self.n_aug > 0
        P_ca = np.ascontiguousarray(self.P[:n_core, n_core:]) if aug else self._no_aug
        out = eskf_kernel.propagate(
            self.x.as_vector(), np.ascontiguousarray(self.P[:n_core, :n_core]), self.prev.dtheta,
            self.prev.dv, self.t_s, self.gyro_rad_s, self.acc_m_s2, t_s, gyro, acc, self._g_W, self._gqg_diag, P_ca,
        )
        xv, P_cc, dth, dv, p_out, q_out, v_out, pd_out, P_ca, dist, dist_h = out
        if aug:
            P = eskf_kernel.with_core_blocks(self.P, P_cc, P_ca)
            self.P = self._advance_blocks(P, Travel(float(t_s[-1] - self.t_s), dist, dist_h, p_out[-1] - self.x.p_WB))
        else:
            self.P = P_cc
        self.P = self._healthy(self.P)
        self.x = NominalState.from_vector(xv)
        self.prev = Increments(dth, dv)
        self.imu_gaps += gaps
        self.t_s, self.gyro_rad_s, self.acc_m_s2 = float(t_s[-1]), gyro[-1].copy(), acc[-1].copy()
        return {"p": p_out, "q": q_out, "v": v_out, "P_diag": pd_out}

    def _healthy(self, P: np.ndarray) -> np.ndarray:
        """``P`` after a prediction, repaired when it is not positive semi-definite to rounding
        (an eigenvalue below ``-1e-9`` of the largest): symmetrized, its eigenvalues floored at
        zero, and counted in ``covariance_repairs`` (as PX4's EKF2 fixes its covariance up). A
        clone makes P exactly singular, which is healthy."""
        if eskf_kernel.positive_semidefinite_to_rounding(P, 0.5e-9):  # the quick, sufficient check
            return P
        w = np.linalg.eigvalsh(P)
        if np.isfinite(w).all() and w[0] >= -1e-9 * max(w[-1], 0.0):
            return P
        if not np.isfinite(P).all():
            raise FilterError("prediction: the covariance is not finite")
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        self.covariance_repairs += 1
        return (V * np.maximum(w, 0.0)) @ V.T

    def predict_to(self, t_s: float, next_t_s: float, next_gyro: np.ndarray, next_acc: np.ndarray) -> None:
        """Propagate to ``t_s`` inside the current IMU interval, the sample interpolated linearly
        between the last one and the next (docs/design.md section 8)."""
        if t_s <= self.t_s:
            return
        a = (t_s - self.t_s) / (next_t_s - self.t_s)
        gyro = (1 - a) * self.gyro_rad_s + a * np.asarray(next_gyro)
        acc = (1 - a) * self.acc_m_s2 + a * np.asarray(next_acc)
        self.predict_batch(np.array([t_s]), gyro[None, :], acc[None, :])

    # ------------------------------------------------------------ the one update

    def gate(self, dof: int) -> float:
        if dof not in self._gate_cache:
            self._gate_cache[dof] = float(2.0 * gammaincinv(dof / 2.0, self.gate_probability))
        return self._gate_cache[dof]

    def _checked(self, r: np.ndarray, H: np.ndarray, R: np.ndarray, kind: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``r``, ``H`` (n columns, or the core's 15: the rest zero) and ``R`` as float arrays
        that fit the filter, else :class:`FilterError` (their values are checked by the update)."""
        if not (_is_float_array(r, 1) and _is_float_array(H, 2) and _is_float_array(R, 2)):  # the models' own: as they are
            r = np.atleast_1d(np.asarray(r, dtype=float))
            H = np.atleast_2d(np.asarray(H, dtype=float))
            R = np.atleast_2d(np.asarray(R, dtype=float))
        m = len(r)
        n = self.P.shape[0]
        if r.ndim != 1 or H.shape not in ((m, n), (m, Idx.N)) or R.shape != (m, m):
            raise FilterError(f"{kind}: shapes r {r.shape}, H {H.shape}, R {R.shape} do not fit")
        return r, H, R

    @property
    def counts(self) -> dict[str, dict[str, int]]:
        """Per update type, how many were accepted and gated (:func:`update_counts`)."""
        return update_counts(self.innovations)

    def _record(self, kind: str, r: np.ndarray, S: np.ndarray, nis: float, accepted: bool) -> Innovation:
        self.innovations.append(Innovation(kind, self.t_s, r, None, nis, accepted))
        return Innovation(kind, self.t_s, r, S, nis, accepted)

    def update(self, r: np.ndarray, H: np.ndarray, R: np.ndarray, kind: str, gate: bool = True) -> Innovation:
        """Gate, Joseph-form update, inject, reset (docs/design.md 3.3; P31-P33), by the compiled
        :func:`uavpose.filter.update.joseph_update` (``reference_update``: by the readable numpy
        routine, the same to 1e-12).

        Refuses non-finite inputs, a non-positive-definite ``S`` or an update that leaves a
        variance <= 0 with :class:`FilterError` before anything in the state changes.
        """
        r, H, R = self._checked(r, H, R, kind)
        threshold = self.gate(len(r)) if gate else np.inf
        rot = self.rotation_starts()
        if self.reference_update:
            for name, a in (("r", r), ("H", H), ("R", R)):
                if not np.isfinite(a).all():
                    raise FilterError(f"{kind}: non-finite {name}")
            status, nis, S, dx, P = kf_update.joseph_update_reference(self.P, r, H, R, threshold, rot)
        else:
            status, nis, S, dx, P = kf_update.joseph_update(np.ascontiguousarray(self.P), r, np.ascontiguousarray(H),
                                                            np.ascontiguousarray(R), threshold, rot)
        if status == kf_update.GATED:
            return self._record(kind, r, S, nis, False)
        if status != kf_update.ACCEPTED:
            raise FilterError(f"{kind}: {_REFUSALS[status]}")
        if self.reference_update:
            self.x = inject(self.x, dx[:Idx.N])
        else:
            xv = kf_update.inject_core(self.x.as_vector(), dx)
            self.x = NominalState(xv[0:3], xv[3:7], xv[7:10], xv[10:13], xv[13:16])
        if self.aug:
            self.aug_x.update(inject_blocks(self.aug, self.aug_x, dx, compiled=not self.reference_update))
        self.P = P
        return self._record(kind, r, S, nis, True)

    def rotation_starts(self) -> np.ndarray:
        """The first index of every rotation error: the core's dtheta and each "rot" block."""
        return self._block_layout()[1]
