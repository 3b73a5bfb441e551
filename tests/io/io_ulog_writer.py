"""A minimal ULog writer for tests (format: docs.px4.io "ULog File Format"), version 1.

Writes: the 16-byte header, a flag-bits message 'B', one format 'F' per topic, one add-logged 'A'
per topic, then data 'D' messages in time order. Fields are (type, name) with types from
uint64_t/float/double/uint8_t/int8_t/uint16_t and arrays as ``float[3]``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

_FMT = {"uint64_t": "Q", "float": "f", "double": "d", "uint8_t": "B", "int8_t": "b", "uint16_t": "H",
        "int16_t": "h", "uint32_t": "I", "int32_t": "i"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path: Path, topics: dict[str, tuple[list[tuple[str, str]], list[tuple]]], t_start_us: int = 0) -> None:
    """``topics``: name -> (fields [(type, name)], rows [tuple of values, first is the timestamp])."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", t_start_us))
    out += _msg("B", bytes(8) + bytes(8) + bytes(24))
    for name, (fields, _) in topics.items():
        out += _msg("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())
    events = []
    for msg_id, (name, (fields, rows)) in enumerate(topics.items()):
        out += _msg("A", struct.pack("<BH", 0, msg_id) + name.encode())
        fmt = "<" + "".join(_pack_code(t) for t, _ in fields)
        for row in rows:
            flat = []
            for v in row:
                flat.extend(np.atleast_1d(v).tolist())
            events.append((int(row[0]), msg_id, struct.pack(fmt, *flat)))
    for _, msg_id, payload in sorted(events, key=lambda e: (e[0], e[1])):
        out += _msg("D", struct.pack("<H", msg_id) + payload)
    Path(path).write_bytes(bytes(out))


def _pack_code(t: str) -> str:
    if "[" in t:
        base, n = t[:-1].split("[")
        return _FMT[base] * int(n)
    return _FMT[t]
