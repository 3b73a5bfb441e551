"""A MAVLink link as ``uavpose live`` receives it (docs/design.md section 15.2): which messages are
taken, what is counted and ignored, and the message log.

Ignored and counted, never decoded into a sample: bytes with a bad CRC (``bad_crc``; other bytes
pymavlink cannot frame: ``bad_data``), a MAVLink 1 frame (``wrong_version``: the session speaks
MAVLink 2, the only version that carries ODOMETRY), a message from another system than the
autopilot's (``other_system``), a packet received twice (``duplicate``: the same sequence number
again within the last 128). Losses are counted from the sequence numbers per (system,
component): a jump forward counts the packets skipped as ``lost``; a packet that arrives after a
later one takes its count back (``reordered``).

The message log is a ``.tlog`` (what pymavlink and the ground stations read): per message, the
companion's receive time (Unix microseconds, big-endian uint64) and the message's bytes; flushed
after every batch of messages, so a killed session leaves a readable log up to its last batch.
"""

from __future__ import annotations

import struct
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

from ..errors import InputError
from .mavlink import mavutil

MAVLINK1_MAGIC = 0xFE


@dataclass
class LinkCounts:
    """What one link delivered: ``received`` = frames parsed, then why some were ignored."""

    received: int = 0
    bad_crc: int = 0
    bad_data: int = 0
    wrong_version: int = 0
    other_system: int = 0
    duplicate: int = 0
    lost: int = 0
    reordered: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


class SeqTracker:
    """Losses, reordering and duplicates from one sender's 8-bit sequence numbers."""

    def __init__(self) -> None:
        self.next: int | None = None
        self.recent: deque[int] = deque(maxlen=128)

    def see(self, seq: int, counts: LinkCounts) -> bool:
        """Count ``seq``; False when the packet is a duplicate (to be ignored)."""
        if seq in self.recent:
            counts.duplicate += 1
            return False
        self.recent.append(seq)
        if self.next is None:
            self.next = (seq + 1) % 256
            return True
        d = (seq - self.next) % 256
        if d < 128:
            counts.lost += d
            self.next = (seq + 1) % 256
        else:
            counts.reordered += 1
            counts.lost = max(counts.lost - 1, 0)
        return True


class LinkFilter:
    """Decides per parsed message whether it is taken (:meth:`accept`), counting the rest.
    ``system``: the autopilot's system id (None: any)."""

    def __init__(self, system: int | None = None) -> None:
        self.system = system
        self.counts = LinkCounts()
        self.seq: dict[tuple[int, int], SeqTracker] = {}

    def accept(self, msg) -> bool:
        c = self.counts
        if msg.get_type() == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            if "CRC" in reason.upper():
                c.bad_crc += 1
            else:
                c.bad_data += 1
            return False
        c.received += 1
        buf = msg.get_msgbuf()
        if buf and buf[0] == MAVLINK1_MAGIC:
            c.wrong_version += 1
            return False
        if self.system is not None and msg.get_srcSystem() != self.system:
            c.other_system += 1
            return False
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        return self.seq.setdefault(key, SeqTracker()).see(msg.get_seq(), c)


class MessageLog:
    """The session's ``.tlog``: every frame received, with the companion's receive time."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.file = open(self.path, "xb")
        except FileExistsError:
            raise InputError(f"--log {self.path}: exists already; choose a new file") from None
        except OSError as e:
            raise InputError(f"--log {self.path}: cannot create it ({e.strerror})") from None
        self.n = 0

    def write(self, buf: bytes, t_unix_s: float | None = None) -> None:
        t = time.time() if t_unix_s is None else t_unix_s
        self.file.write(struct.pack(">Q", int(t * 1e6)) + bytes(buf))
        self.n += 1

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def open_connection(url: str, flag: str, source_system: int, source_component: int, input: bool = True):
    """A pymavlink connection of ``url`` (``udpin:HOST:PORT``, ``udpout:...``, ``tcp:...``, a serial
    device ``/dev/ttyX[,BAUD]``, a ``.tlog`` file); an ``InputError`` naming ``flag`` if it cannot open."""
    mu = mavutil()
    device, _, baud = url.partition(",")
    try:
        conn = mu.mavlink_connection(device, baud=int(baud) if baud else 115200, source_system=source_system,
                                     source_component=source_component, input=input, autoreconnect=True)
    except (OSError, ValueError) as e:
        raise InputError(f"{flag} {url}: cannot open it ({e})") from None
    conn.mav.robust_parsing = True
    return conn


def check_url(url: str, flag: str) -> str:
    """What a MAVLink URL must look like before anything is opened: ``udpin:``, ``udpout:``,
    ``udp:``, ``tcp:``, ``tcpin:`` with HOST:PORT (port 1-65535), or a serial device path."""
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("udpin", "udpout", "udp", "tcp", "tcpin", "udpbcast"):
        host, _, port = rest.rpartition(":")
        if not (host and port.isdigit() and 0 < int(port) < 65536):
            raise InputError(f"{flag} {url!r}: expected {scheme}:HOST:PORT with a port 1-65535")
        return url
    device, _, baud = url.partition(",")
    if device.startswith("/dev/") and (not baud or (baud.isdigit() and int(baud) > 0)):
        return url
    raise InputError(f"{flag} {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial "
                     "device /dev/...[,BAUD]")


__all__ = ["LinkCounts", "LinkFilter", "MessageLog", "SeqTracker", "check_url", "open_connection"]
