"""The VO front end on a dataset's own camera frames (``uavpose run --vo-frontend``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..dataset import CameraModel, ImageStream, VoStream
from .config import VoConfig
from .gyro import GyroPrior
from .run import image_frames, run_vo


def vo_from_images(images: ImageStream, camera: CameraModel, config: VoConfig | None = None,
                   gyro: GyroPrior | None = None) -> tuple[VoStream, dict]:
    """The front end over a dataset's own frames (paths or in-memory), on the dataset's clock;
    ``gyro`` the rotation prior (:class:`uavpose.vo.gyro.GyroPrior`) on the same clock, or None."""
    if images.paths is not None:
        t_ns = np.round((images.t_s - images.t_s[0]) * 1e9).astype(np.int64)
        t_first = float(images.t_s[0])
        frames = ((t_first + t, img) for t, img in image_frames([Path(p) for p in images.paths], t_ns))
    else:
        frames = zip(images.t_s.tolist(), images.frames)
    return run_vo(frames, camera, config, gyro)


__all__ = ["vo_from_images"]
