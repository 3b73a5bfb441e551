"""The output predictor of the streaming estimator (docs/design.md 8.1): the core of the fusion
filter (nominal state and 15x15 covariance) propagated sample by sample by the compiled kernel
of the batch prediction, without updates. The core's propagation does not depend on the
augmented states, so its outputs are the batch loop's to the last bit."""

from __future__ import annotations

import numpy as np

from ..filter import kernel
from ..filter.eskf import Eskf, Idx
from ..filter.propagation import noise_diagonal


class OutputPredictor:
    """Starts from a filter's state and carries it on through the IMU samples given."""

    def __init__(self, kf: Eskf) -> None:
        self.x = kf.x.as_vector()
        self.P = np.ascontiguousarray(kf.P[:Idx.N, :Idx.N])
        self.dtheta, self.dv = kf.prev.dtheta, kf.prev.dv
        self.t_s, self.gyro_rad_s, self.acc_m_s2 = kf.t_s, kf.gyro_rad_s, kf.acc_m_s2
        self.b_a, self.b_g = kf.x.b_a, kf.x.b_g  # constant through a prediction
        self._g_W = np.array([0.0, 0.0, -kf.gravity_m_s2])
        self._gqg_diag = noise_diagonal(kf.imu)
        self._no_aug = np.zeros((Idx.N, 1))

    def copy(self) -> "OutputPredictor":
        """An independent copy (a propagation replaces the arrays, never writes into them)."""
        new = object.__new__(OutputPredictor)
        new.__dict__.update(self.__dict__)
        return new

    def propagate(self, t_s: np.ndarray, gyro_rad_s: np.ndarray,
                  acc_m_s2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        """Through validated samples (increasing, after ``t_s``); the last one's ``p, q, v,
        diag(P)`` (None for no samples)."""
        if len(t_s) == 0:
            return None
        out = kernel.propagate(self.x, self.P, self.dtheta, self.dv, self.t_s, self.gyro_rad_s, self.acc_m_s2,
                               t_s, gyro_rad_s, acc_m_s2, self._g_W, self._gqg_diag, self._no_aug)
        self.x, self.P, self.dtheta, self.dv = out[0], out[1], out[2], out[3]
        self.t_s, self.gyro_rad_s, self.acc_m_s2 = float(t_s[-1]), gyro_rad_s[-1].copy(), acc_m_s2[-1].copy()
        return out[4][-1], out[5][-1], out[6][-1], out[7][-1]
