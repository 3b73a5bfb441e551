"""The VO frame V in W (DESIGN.md section 7) and the rotation average used while collecting scale pairs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import make_pose


def average_rotation(rotations: list[np.ndarray]) -> np.ndarray:
    """Chordal L2 mean of rotation matrices (projection of the arithmetic mean onto SO(3))."""
    m = np.sum(rotations, axis=0)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def R_WV_from_frame(R_WB: np.ndarray, R_BC: np.ndarray, R_VC: np.ndarray) -> np.ndarray:
    """``R_WV = R_WB R_BC R_VC^T`` (DESIGN.md section 6): needs no scale."""
    return R_WB @ R_BC @ R_VC.T


@dataclass(frozen=True)
class VoAnchor:
    """``T_WV`` fixed at the first VO pose ``k0`` after the scale is accepted (DESIGN.md section 7).

    ``p_WV = p_WC(k0) - lambda R_WV p_VC(k0)``: kept as the anchor so a re-estimated lambda
    moves ``T_WV`` with it.
    """

    R_WV: np.ndarray
    p_WC_k0: np.ndarray
    p_VC_k0: np.ndarray
    segment: int

    @staticmethod
    def at_frame(
        R_WB: np.ndarray, p_WB: np.ndarray, T_BC: np.ndarray, p_VC: np.ndarray, R_WV: np.ndarray, segment: int
    ) -> "VoAnchor":
        """Anchor at frame k0. ``R_WV`` is the average over the scale-phase frames (DESIGN.md 6):
        one frame's R_VC would carry its whole attitude error into every later pose (a 3 deg
        error tilts a 150 m path by 8 m), so the average is used instead of frame k0 alone."""
        p_BC = T_BC[:3, 3]
        return VoAnchor(np.asarray(R_WV, float), p_WB + R_WB @ p_BC, np.asarray(p_VC, float), segment)

    def T_WV(self, scale: float) -> np.ndarray:
        return make_pose(self.R_WV, self.p_WC_k0 - scale * self.R_WV @ self.p_VC_k0)
