"""Grey 8-bit PNG encoding with zlib only (cv2 belongs to ``uavpose.vo``; docs/design.md section 10).

Used by the writers to store in-memory frames as files; reading images is the VO's business.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from ..errors import InputError


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def encode_png_gray(img: np.ndarray) -> bytes:
    """PNG bytes of a uint8 H x W image (colour type 0, bit depth 8, filter 0 on every row)."""
    a = np.asarray(img)
    if a.ndim != 2 or a.dtype != np.uint8:
        raise InputError(f"image: expected a uint8 H x W array, got {a.dtype} {a.shape}")
    h, w = a.shape
    raw = np.hstack([np.zeros((h, 1), np.uint8), a]).tobytes()
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw, 6)) + _chunk(b"IEND", b"")
