"""Per-stream bookkeeping of what each measurement became."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class StreamCounts:
    """Per-stream counts (summary.json): read = used + gated + unused + late + dropped."""

    read: int = 0
    used: int = 0
    gated: int = 0
    unused: int = 0  # arrived in a phase that does not fuse it (before scale, no T_WV, out of reach)
    late: int = 0
    dropped: int = 0  # malformed, refused before it reached the filter
