"""Streaming: measurements in arrival order, each fused at its own stamp within a horizon, one
output per IMU sample at once (docs/design.md 8.1)."""

from .estimator import OnlineEstimator, OnlineState
from .feed import Delay, OnlineRun, arrival_order, feed, start_online

__all__ = ["Delay", "OnlineEstimator", "OnlineRun", "OnlineState", "arrival_order", "feed", "start_online"]
