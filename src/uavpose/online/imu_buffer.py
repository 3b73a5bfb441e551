"""The IMU samples of the streaming estimator's horizon (docs/design.md 8.1): appended one by one,
read as contiguous spans for the batch propagation, forgotten from the front."""

from __future__ import annotations

import numpy as np


class ImuBuffer:
    """Samples in time order: ``t_s`` [s], ``gyro_rad_s`` and ``acc_m_s2`` (3 each) in B.
    Index 0 is the oldest sample kept."""

    def __init__(self, capacity: int = 1024) -> None:
        self._t = np.empty(capacity)
        self._w = np.empty((capacity, 3))
        self._f = np.empty((capacity, 3))
        self._start = 0
        self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    def append(self, t_s: float, gyro_rad_s: np.ndarray, acc_m_s2: np.ndarray) -> None:
        if self._end == len(self._t):
            self._make_room()
        i = self._end
        self._t[i], self._w[i], self._f[i] = t_s, gyro_rad_s, acc_m_s2
        self._end += 1

    def _make_room(self) -> None:
        """Move the kept samples to the front; grow when they fill more than half."""
        n = len(self)
        cap = len(self._t) * 2 if n > len(self._t) // 2 else len(self._t)
        for name in ("_t", "_w", "_f"):
            old = getattr(self, name)
            new = np.empty((cap,) + old.shape[1:])
            new[:n] = old[self._start:self._end]
            setattr(self, name, new)
        self._start, self._end = 0, n

    def after(self, t_s: float) -> int:
        """Index of the first sample later than ``t_s`` (``len`` if none)."""
        return int(np.searchsorted(self._t[self._start:self._end], t_s, side="right"))

    def span(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples ``k0`` to ``k1 - 1`` (views: valid until the next append)."""
        a, b = self._start + k0, self._start + k1
        return self._t[a:b], self._w[a:b], self._f[a:b]

    def sample(self, k: int) -> tuple[float, np.ndarray, np.ndarray]:
        i = self._start + k
        return float(self._t[i]), self._w[i], self._f[i]

    def drop_through(self, t_s: float) -> None:
        """Forget the samples at or before ``t_s``."""
        self._start += self.after(t_s)
