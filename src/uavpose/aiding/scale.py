"""Monocular scale by weighted least squares over height-change pairs (docs/design.md section 6; the
paper's (P6)-(P9), with recency weights and the standard error (P9) lacks)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config import ScaleConfig


def wls_scale(z: np.ndarray, h: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """``lambda = sum w z h / sum w z^2`` (P9) and its standard error ``sigma_lambda``.

    ``s^2 = sum w (h - lambda z)^2 / (n - 1)``, ``sigma = sqrt(s^2 / sum w z^2)``; with one pair
    the standard error is infinite.
    """
    z, h, w = (np.asarray(a, dtype=float) for a in (z, h, w))
    szz = float(np.sum(w * z * z))
    if len(z) == 0 or szz <= 0.0:
        return float("nan"), float("inf")
    lam = float(np.sum(w * z * h) / szz)
    if len(z) < 2:
        return lam, float("inf")
    s2 = float(np.sum(w * (h - lam * z) ** 2) / (len(z) - 1))
    return lam, float(np.sqrt(s2 / szz))


@dataclass(frozen=True)
class ScalePair:
    """One pair: VO height change ``z`` [VO units], range height change ``h`` [m] over [t0, t1]."""

    t0_s: float
    t1_s: float
    z: float
    h: float
    used: bool
    reason: str = ""


@dataclass
class ScaleEstimator:
    """Accumulates pairs, gates them, and keeps the current WLS estimate (docs/design.md section 6)."""

    cfg: ScaleConfig
    pairs: list[ScalePair] = field(default_factory=list)
    history: list[tuple[float, float, float, int]] = field(default_factory=list)  # (t, lambda, sigma, n)
    residual_floor_m: float = 0.02

    def _used(self) -> list[ScalePair]:
        return [p for p in self.pairs if p.used]

    def add(self, t0_s: float, t1_s: float, z: float, h: float) -> ScalePair:
        """Gate and record a pair; returns it with ``used`` and the reason when not."""
        reason = ""
        if not (np.isfinite(z) and np.isfinite(h)):
            reason = "non-finite pair"
        elif abs(h) < self.cfg.min_dh_m:
            reason = "small height change"
        elif abs(z) <= 0.0:
            reason = "no visual change"
        elif np.sign(z) != np.sign(h):
            reason = "opposite signs"
        else:
            used = self._used()
            if len(used) >= 3:
                lam, _ = self.estimate()
                res = np.array([p.h - lam * p.z for p in used])
                s = max(float(np.sqrt(np.mean(res**2))), self.residual_floor_m)
                if abs(h - lam * z) > self.cfg.outlier_sigma * s:
                    reason = "outlier"
        pair = ScalePair(t0_s, t1_s, float(z), float(h), reason == "", reason)
        self.pairs.append(pair)
        if pair.used:
            lam, sig = self.estimate()
            self.history.append((t1_s, lam, sig, len(self._used())))
        return pair

    def weights(self) -> np.ndarray:
        n = len(self._used())
        return self.cfg.gamma ** np.arange(n - 1, -1, -1, dtype=float)

    def estimate(self) -> tuple[float, float]:
        """Current ``(lambda, sigma_lambda)`` over the used pairs."""
        used = self._used()
        return wls_scale(np.array([p.z for p in used]), np.array([p.h for p in used]), self.weights())

    @property
    def n_used(self) -> int:
        return len(self._used())

    def accepted(self) -> bool:
        """``n >= min_pairs`` and ``sigma / lambda <= max_rel_sigma`` (docs/design.md section 6)."""
        if self.n_used < self.cfg.min_pairs:
            return False
        lam, sig = self.estimate()
        return bool(lam > 0 and sig / lam <= self.cfg.max_rel_sigma)

    def prior(self) -> tuple[float, float] | None:
        """lambda's prior as a filter state (vision.scale_mode "state"): ``(lambda_hat, sigma)``
        once ``prior_min_pairs`` pairs are used and ``sigma_lambda / lambda_hat <=
        prior_max_rel_sigma``, the sigma inflated by ``prior_sigma_factor`` and at least
        ``prior_min_rel_sigma lambda_hat``; None before (docs/design.md 6)."""
        c = self.cfg
        if self.n_used < c.prior_min_pairs:
            return None
        lam, sig = self.estimate()
        if not (lam > 0 and np.isfinite(sig) and sig / lam <= c.prior_max_rel_sigma):
            return None
        return lam, max(c.prior_sigma_factor * sig, c.prior_min_rel_sigma * lam)

    def settled(self, t_s: float) -> bool:
        """Not :meth:`accepted`, but ``n >= min_pairs``, lambda positive and no pair used for
        ``accept_after_s`` before ``t_s`` (the climb is over): accept it as it is (ScaleConfig)."""
        if self.cfg.accept_after_s <= 0.0 or self.n_used < self.cfg.min_pairs:
            return False
        lam, _ = self.estimate()
        return bool(lam > 0 and t_s - self._used()[-1].t1_s >= self.cfg.accept_after_s)
