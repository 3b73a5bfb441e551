"""Monocular visual odometry front end (ORB-SLAM style, no loop closing, bounded map).

The only package of uavpose that imports OpenCV. docs/design.md sections 1 and 10.
"""

from .camera import Camera
from .config import VoConfig
from .gyro import GyroPrior
from .run import run_vo, run_vo_folder
from .tracking import TrackingState, VisualOdometry, VoFrameResult

__all__ = ["Camera", "GyroPrior", "VoConfig", "VisualOdometry", "VoFrameResult", "TrackingState", "run_vo", "run_vo_folder"]
