"""Readers and writers of the formats users have; each reader returns a :class:`uavpose.dataset.Dataset`.

:func:`read_dataset` picks the reader from the path: a folder with ``mav0/`` or ``imu0/`` is an ASL
folder, a ``.bag`` file or a folder with ``metadata.yaml`` a ROS bag, a ``.ulg`` file a PX4 ULog.
``rosbags`` and ``pyulog`` are imported only when their formats are read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..dataset import Dataset
from ..errors import InputError
from .asl import read_asl, write_asl
from .kalibr import read_kalibr, read_kalibr_camchain, read_kalibr_imu
from .table import MAX_BAD_FRACTION, ReadReport
from .trajectory import (Trajectory, detect_format, read_trajectory, write_euroc_gt, write_kitti, write_orbslam3,
                         write_trajectory, write_tum)


def dataset_format(path: str | Path) -> str:
    """``asl``, ``rosbag`` or ``ulog`` for ``path`` (rule in the module docstring)."""
    path = Path(path)
    if path.is_dir():
        if (path / "mav0").is_dir() or (path / "imu0").is_dir():
            return "asl"
        if (path / "metadata.yaml").is_file():
            return "rosbag"
    elif path.suffix.lower() == ".bag":
        return "rosbag"
    elif path.suffix.lower() == ".ulg":
        return "ulog"
    elif path.suffix.lower() in (".db3", ".mcap") and (path.parent / "metadata.yaml").is_file():
        return "rosbag"
    raise InputError(f"{path}: not an ASL folder, a ROS bag or a ULog file")


def read_dataset(path: str | Path, **kwargs: Any) -> Dataset:
    """Read ``path`` with the reader its format needs; ``kwargs`` go to that reader."""
    fmt = dataset_format(path)
    if fmt == "asl":
        return read_asl(path, **kwargs)
    if fmt == "rosbag":
        from .rosbag import read_bag

        p = Path(path)
        return read_bag(p.parent if p.suffix.lower() in (".db3", ".mcap") else p, **kwargs)
    from .ulog import read_ulog

    return read_ulog(path, **kwargs)


__all__ = ["MAX_BAD_FRACTION", "ReadReport", "Trajectory", "dataset_format", "detect_format", "read_asl",
           "read_dataset", "read_kalibr", "read_kalibr_camchain", "read_kalibr_imu", "read_trajectory",
           "write_asl", "write_euroc_gt", "write_kitti", "write_orbslam3", "write_trajectory", "write_tum"]
