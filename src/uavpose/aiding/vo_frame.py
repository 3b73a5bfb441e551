"""The VO frame V in W (docs/design.md section 7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import make_pose


def R_WV_from_frame(R_WB: np.ndarray, R_BC: np.ndarray, R_VC: np.ndarray) -> np.ndarray:
    """``R_WV = R_WB R_BC R_VC^T`` (docs/design.md section 6): needs no scale."""
    return R_WB @ R_BC @ R_VC.T


@dataclass(frozen=True)
class VoAnchor:
    """``T_WV`` anchored at a VO pose ``k0``: the segment's first frame, the one that defines V
    (docs/design.md section 7, and its deviation in :meth:`uavpose.aiding.vision.VisionAiding.anchor_at_first`).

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
        """Anchor at frame k0 with ``R_WV`` given (the pipeline takes it at the segment's first
        frame, see :class:`uavpose.aiding.vision.VisionAiding`)."""
        p_BC = T_BC[:3, 3]
        return VoAnchor(np.asarray(R_WV, float), p_WB + R_WB @ p_BC, np.asarray(p_VC, float), segment)

    def T_WV(self, scale: float) -> np.ndarray:
        return make_pose(self.R_WV, self.p_WC_k0 - scale * self.R_WV @ self.p_VC_k0)
