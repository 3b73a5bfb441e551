"""Augmented states: blocks of the error state after the 15 core ones, and how each moves.

A block is a clone ``e = J dx + w`` of the error state (``w`` independent, covariance ``P_own``),
either a vector (``kind`` "vec", added on injection) or a rotation (``kind`` "rot", a 3x3 nominal
value, ``R <- R Exp(e)``). Between updates it follows one process:

- :class:`Constant`: it stays put;
- :class:`RandomWalk`: it gains ``q_psd dt`` of variance per component;
- :class:`GaussMarkov`: a stationary first- or second-order Gauss-Markov process in time, in the
  distance the body travels or in its horizontal distance only, its noise optionally along the
  axes of a frame (:func:`with_noise_frame`);
- :class:`PathScaleDrift`: a relative error of every step of the body's path and the
  displacement error it has built up.

Pure functions: the caller (:class:`uavpose.filter.eskf.Eskf`) holds the blocks, their nominal
values and the covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, Union

import numpy as np

from ..errors import FilterError
from ..geometry import quat_exp, quat_to_rot
from . import augmented_kernel as aug_kernel
from . import kernel_so3 as so3
from .state import Idx


@dataclass(frozen=True)
class Constant:
    """The block stays put between updates."""


@dataclass(frozen=True, eq=False)
class RandomWalk:
    """A random walk in time: ``q_psd`` [unit^2/s] per component, or one for all."""

    q_psd: float | np.ndarray


@dataclass(frozen=True, eq=False)
class GaussMarkov:
    """A stationary Gauss-Markov process of standard deviation ``sigma`` (per component, or one
    for all) and correlation ``length`` [s, or m when ``per`` is a distance] in ``per``: the time,
    the distance the body travels or its horizontal distance (in W's x-y: the block holds while
    the body climbs vertically, as it does while it hovers).

    Order 1: over ``s`` the block decays by ``a = exp(-s / length)`` and gains
    ``sigma^2 (1 - a^2)``. Order 2: the critically damped process ``e'' = -2 e'/L - e/L^2 + w``
    (smooth), the block ``[e, de/ds]`` twice the size of ``sigma``."""

    sigma: float | np.ndarray
    length: float
    order: int
    per: Literal["time", "distance", "horizontal_distance"]


@dataclass(frozen=True, eq=False)
class PathScaleDrift:
    """A block ``[psi (3), l]``: ``l`` a relative error of every step of the body's path (a random
    walk in time of PSD ``q_psd`` [1/s]) and ``psi`` the displacement error it has built up,
    ``psi <- psi + l dp`` over each step ``dp`` of the body in W (``p' = sum (1 + l_k) dp_k``: the
    scale of each increment, not of the whole path)."""

    q_psd: float


Process = Union[Constant, RandomWalk, GaussMarkov, PathScaleDrift]


@dataclass(frozen=True, eq=False)
class AugBlock:
    """An augmented error-state block: ``name``, ``kind`` ("vec" or "rot"), first index, size, its
    process and, for a Gauss-Markov block, the frame its noise is driven along (None: its own axes)."""

    name: str
    kind: str
    start: int
    size: int
    process: Process
    noise_frame: np.ndarray | None = None


@dataclass(frozen=True)
class Travel:
    """What the body did over one prediction: ``dt_s`` [s], the distance it travelled
    ``distance_m``, ``horizontal_distance_m`` of it in W's x-y, and its displacement ``disp_W`` [m]."""

    dt_s: float
    distance_m: float
    horizontal_distance_m: float
    disp_W: np.ndarray


def markov_transition(order: int, sigma: np.ndarray, length: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition over ``s`` and stationary covariance of a Gauss-Markov block (per component).

    Order 1: ``A = exp(-s/L) I``, ``P_inf = diag(sigma^2)``. Order 2 (critically damped,
    ``e'' = -2 e'/L - e/L^2 + w``), state ``[e (k), e' (k)]``: per component
    ``A = exp(-s/L) [[1 + s/L, s], [-s/L^2, 1 - s/L]]``, ``P_inf = diag(sigma^2, sigma^2/L^2)``."""
    k = sigma.size
    a = np.exp(-s / length)
    if order == 1:
        return a * np.eye(k), np.diag(sigma**2)
    b = 1.0 / length
    A = np.zeros((2 * k, 2 * k))  # kron([[1 + bs, s], [-b^2 s, 1 - bs]] a, I_k), filled directly
    i = np.arange(k)
    A[i, i], A[i, k + i] = a * (1.0 + b * s), a * s
    A[k + i, i], A[k + i, k + i] = -a * b * b * s, a * (1.0 - b * s)
    return A, np.diag(np.concatenate([sigma**2, b * b * sigma**2]))


# ---------------------------------------------------------------- adding and dropping blocks


def _resolved(name: str, kind: str, size: int, process: Process) -> Process:
    """``process`` checked against the block, ``sigma`` broadcast to every component."""
    if isinstance(process, GaussMarkov):
        sigma = np.atleast_1d(np.asarray(process.sigma, dtype=float))
        order = process.order
        k = size // order if order in (1, 2) else 0
        if k == 0 or k * order != size or sigma.size not in (1, k) or not float(process.length) > 0.0:
            raise FilterError(f"state.{name}: a Gauss-Markov block of order {order} needs {order} x {sigma.size} "
                              f"values and a positive length, got {size} values")
        if process.per not in ("time", "distance", "horizontal_distance"):
            raise FilterError(f"state.{name}: a Gauss-Markov process per 'time', 'distance' or "
                              f"'horizontal_distance', got {process.per!r}")
        return replace(process, sigma=np.broadcast_to(sigma, (k,)).copy(), length=float(process.length))
    if isinstance(process, PathScaleDrift):
        if size != 4 or kind != "vec" or np.size(process.q_psd) != 1:
            raise FilterError(f"state.{name}: a path-scale block is a vector [psi (3), l] with one PSD, got {size} values")
        return PathScaleDrift(float(np.asarray(process.q_psd, dtype=float).ravel()[0]))
    if isinstance(process, RandomWalk):
        return RandomWalk(np.broadcast_to(np.asarray(process.q_psd, dtype=float), (size,)).copy())
    if isinstance(process, Constant):
        return process
    raise FilterError(f"state.{name}: not a process: {process!r}")


def new_block(name: str, kind: str, value: np.ndarray, J: np.ndarray, P_own: np.ndarray, process: Process,
              blocks: list[AugBlock], n: int) -> tuple[AugBlock, np.ndarray, np.ndarray, np.ndarray]:
    """The block ``name`` after ``blocks`` in an ``n``-state filter, checked: returns it, its
    nominal value, ``J`` (size x n) and ``P_own`` (size x size) as float arrays."""
    if any(b.name == name for b in blocks):
        raise FilterError(f"state.{name}: already in the state")
    value = np.array(value, dtype=float)
    size = 3 if kind == "rot" else value.size
    J = np.atleast_2d(np.asarray(J, dtype=float))
    P_own = np.atleast_2d(np.asarray(P_own, dtype=float))
    if J.shape != (size, n) or P_own.shape != (size, size) or not (np.isfinite(J).all() and np.isfinite(P_own).all()):
        raise FilterError(f"state.{name}: J {J.shape} and P_own {P_own.shape} do not fit a {n}-state filter")
    return AugBlock(name, kind, n, size, _resolved(name, kind, size, process)), value, J, P_own


def clone_covariance(P: np.ndarray, J: np.ndarray, P_own: np.ndarray) -> np.ndarray:
    """The covariance with ``e = J dx + w`` appended: ``[[P, P J^T], [J P, J P J^T + P_own]]``."""
    PJ = P @ J.T
    out = np.block([[P, PJ], [PJ.T, J @ PJ + P_own]])
    return 0.5 * (out + out.T)


def reclone_covariance(P: np.ndarray, cols: slice, J: np.ndarray, P_own: np.ndarray) -> np.ndarray:
    """The covariance with the block in ``cols`` cloned again, ``e = J dx + w``: its rows and
    columns ``J P``, its own block ``J P J^T + P_own``. ``J`` must be zero on the block's own
    columns (the new value does not depend on the old)."""
    if np.any(J[:, cols] != 0.0):
        raise FilterError("a block cloned again may not depend on its old value")
    JP = J @ P
    out = P.copy()
    out[cols, :] = JP
    out[:, cols] = JP.T
    out[cols, cols] = JP @ J.T + P_own
    return 0.5 * (out + out.T)


def drop_blocks(P: np.ndarray) -> np.ndarray:
    """The covariance with every augmented block marginalized out: the core's alone."""
    return P[:Idx.N, :Idx.N].copy()


def with_noise_frame(block: AugBlock, M: np.ndarray) -> AugBlock:
    """The Gauss-Markov ``block`` (k components per order, M k x k) driven along the axes of the
    rotation ``M``: ``sigma`` is per axis of M, the state in the block's own frame. Its transition
    commutes with M, so only the noise turns: ``Q <- M Q M^T``. M may also shape the noise
    (columns of other lengths than one, or zero)."""
    M = np.asarray(M, dtype=float)
    if not isinstance(block.process, GaussMarkov) or M.shape != (block.process.sigma.size,) * 2:
        raise FilterError(f"state.{block.name}: no Gauss-Markov block that a {M.shape} noise frame fits")
    return replace(block, noise_frame=M)


# ---------------------------------------------------------------- the blocks between updates


def _markov_step(block: AugBlock, s: float) -> tuple[np.ndarray, np.ndarray]:
    """A Gauss-Markov block's transition over ``s`` and the noise it gains, ``P_inf - A P_inf A^T``
    (exact for a stationary process; composes over batches), turned by its noise frame.

    Computed by numpy on the compiled path too: over a tiny ``s`` (a hover) it is a difference
    of nearly equal numbers, and its rounding decides whether the variance of a state cloned
    with none (some 1e-17) comes out positive; an update that leaves a variance <= 0 is refused.
    Other arithmetic would move those rounding-level decisions, and the results with them."""
    gm = block.process
    Ab, Pinf = markov_transition(gm.order, gm.sigma, gm.length, s)
    Qb = Pinf - Ab @ Pinf @ Ab.T
    if block.noise_frame is not None:  # Q <- K Q K^T, K = diag(M, .., M)
        M = block.noise_frame
        k = len(M)
        for r in range(gm.order):
            for c in range(gm.order):
                Qb[k * r:k * r + k, k * c:k * c + k] = M @ Qb[k * r:k * r + k, k * c:k * c + k] @ M.T
    return Ab, Qb


def _path_scale_step(block: AugBlock, travel: Travel) -> tuple[np.ndarray, np.ndarray]:
    """``psi <- psi + l dp`` and the integrated walk's ``q [[dp dp^T dt/3, dp dt/2], [., dt]]``."""
    d = np.asarray(travel.disp_W, dtype=float)
    q = block.process.q_psd * travel.dt_s
    Ab = np.eye(4)
    Ab[:3, 3] = d
    Qb = np.empty((4, 4))  # filled directly (np.block costs more than the rest of the step)
    Qb[:3, :3] = np.outer(d, d) / 3.0
    Qb[:3, 3] = Qb[3, :3] = d / 2.0
    Qb[3, 3] = 1.0
    return Ab, q * Qb


def _markov_argument(gm: GaussMarkov, travel: Travel) -> float:
    if gm.per == "time":
        return travel.dt_s
    return travel.horizontal_distance_m if gm.per == "horizontal_distance" else travel.distance_m


def block_steps(blocks: list[AugBlock], travel: Travel, compiled: bool = False) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Transition and noise ``(A_b, Q_b)`` of each block that moves over ``travel``: a
    Gauss-Markov block once its time or distance advances, a path-scale block always (its walk
    goes on in time). ``compiled``: the path-scale step by :mod:`uavpose.filter.augmented_kernel`
    (the same to 1e-12)."""
    steps = {}
    for b in blocks:
        if isinstance(b.process, GaussMarkov):
            s = _markov_argument(b.process, travel)
            if s > 0.0:  # numpy on both paths: see _markov_step
                steps[b.name] = _markov_step(b, s)
        elif isinstance(b.process, PathScaleDrift):
            if compiled:
                steps[b.name] = aug_kernel.path_scale_step(b.process.q_psd, travel.dt_s,
                                                           np.asarray(travel.disp_W, dtype=float))
            else:
                steps[b.name] = _path_scale_step(b, travel)
    return steps


def advance_blocks(blocks: list[AugBlock], values: dict[str, np.ndarray], P: np.ndarray,
                   travel: Travel, compiled: bool = False, in_place: bool = False,
                   ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The augmented blocks over ``travel``: returns the covariance and the nominal values after
    it. Random walks gain ``q dt``; a moving block (:func:`block_steps`) goes by its transition
    ``A_b`` (nominal and covariance) and gains its ``Q_b``. ``P``'s core-augmented block has been
    propagated by the core's Phi already. ``compiled``: the steps and turns by
    :mod:`uavpose.filter.augmented_kernel` (the same to 1e-12). ``in_place``: ``P`` (C-ordered
    float) is changed and returned, not copied (a caller's own fresh copy)."""
    P = P if in_place else np.array(P, dtype=float)  # a copy, C-ordered
    for b in blocks:
        if isinstance(b.process, RandomWalk):
            d = np.arange(b.start, b.start + b.size)
            P[d, d] += b.process.q_psd * travel.dt_s
    steps = block_steps(blocks, travel, compiled)
    values = dict(values)
    for b in blocks:  # A = blkdiag(I, A_b, ..): each moving block's rows and columns, in place
        if b.name in steps:
            Ab, Qb = steps[b.name]
            if compiled:
                aug_kernel.turn_block(P, b.start, Ab, Qb)
            else:
                sl = slice(b.start, b.start + b.size)
                P[:, sl] = P[:, sl] @ Ab.T
                P[sl, :] = Ab @ P[sl, :]
            values[b.name] = Ab @ values[b.name]
    if not compiled:
        for b in blocks:
            if b.name in steps:
                sl = slice(b.start, b.start + b.size)
                P[sl, sl] += steps[b.name][1]
    return P, values


# ---------------------------------------------------------------- the blocks in an update


def inject_blocks(blocks: list[AugBlock], values: dict[str, np.ndarray], dx: np.ndarray,
                  compiled: bool = False) -> dict[str, np.ndarray]:
    """The blocks' nominal values with their part of ``dx`` added: ``R <- R Exp(e)`` for a
    rotation, ``x <- x + e`` for a vector. ``compiled``: the rotations by
    :mod:`uavpose.filter.kernel_so3` (the same to 1e-12)."""
    out = dict(values)
    for b in blocks:
        e = dx[b.start:b.start + b.size]
        if b.kind == "rot" and compiled:
            out[b.name] = so3.mat3(np.ascontiguousarray(values[b.name], dtype=float), so3.so3_exp(e))
        elif b.kind == "rot":
            out[b.name] = values[b.name] @ quat_to_rot(quat_exp(e))
        else:
            out[b.name] = values[b.name] + e.reshape(values[b.name].shape)
    return out
