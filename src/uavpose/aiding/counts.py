"""Per-stream bookkeeping of what each measurement became."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..errors import FilterError

if TYPE_CHECKING:
    from ..filter.eskf import Eskf, Innovation

log = logging.getLogger(__name__)


@dataclass
class StreamCounts:
    """Per-stream counts (summary.json): read = used + gated + unused + late + dropped."""

    read: int = 0
    used: int = 0
    gated: int = 0
    unused: int = 0  # arrived in a phase that does not fuse it (before scale, no T_WV, out of reach)
    late: int = 0
    dropped: int = 0  # malformed, refused before it reached the filter


def fuse_or_refuse(kf: "Eskf", model: tuple, kind: str, counts: StreamCounts) -> "Innovation | None":
    """``kf.update(*model)``, or None when the filter refuses the update (a non-finite residual or
    H, an innovation covariance that is not positive definite): then the state is untouched, the
    measurement is counted ``dropped`` and the refusal logged."""
    try:
        return kf.update(*model, kind=kind)
    except FilterError as e:
        counts.dropped += 1
        log.warning("%s at t = %.3f s refused by the filter, state untouched: %s", kind, kf.t_s, e)
        return None
