"""Opening a ROS 1 or ROS 2 bag for :mod:`uavpose.io.rosbag`, whole or, when cut short, as far as it parses.

:func:`open_bag` returns a :class:`Bag` (``connections``, ``messages(connections=...)``,
``deserialize``). A bag that opens normally is read through ``rosbags``' readers. One that does not
is scanned instead, and ``Bag.damage`` says so and how much was read:

* ROS 1 ``.bag`` (format 2.0: records of a length-prefixed header and data; connections and messages
  inside chunks, an index at the end): a bag cut short has no index, so the records are read in file
  order until one is incomplete; an uncompressed chunk that is cut keeps its complete messages, a
  cut compressed chunk is lost (its bytes count as not parsed);
* ROS 2 sqlite3 bag: the database (zero-padded in memory to the size its header declares, which
  sqlite otherwise refuses) is read in row order of the ``messages`` table until sqlite finds a
  missing or damaged page; the message types come from the Humble type store. ``bytes_read`` is
  the file's size, ``bytes_total`` the size its header declares;
* other storages (mcap, whose index is at its end) are not scanned: a cut one is an error.

The type store built from a bag's message definitions is cached by those definitions (rosbags
compiles a deserializer per type and store: ~0.1 s a bag otherwise).
"""

from __future__ import annotations

import functools
import io
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from ..errors import InputError

ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_MSGDATA, _OP_CHUNK, _OP_CONNECTION = 2, 5, 7


@dataclass(frozen=True)
class Topic:
    """A connection found by a scan (the fields of rosbags' ``Connection`` that the reader uses)."""

    id: int
    topic: str
    msgtype: str
    msgdef: str = ""


@dataclass
class Bag:
    """An open bag: ``connections`` (``.id``, ``.topic``, ``.msgtype``), messages, deserialization.

    ``damage``: None for a bag read whole, else ``{"reason", "bytes_read", "bytes_total"}`` of a
    scan (``bytes_read`` None when the storage cannot tell, sqlite).
    """

    connections: list[Any]
    is2: bool
    typestore: Any
    reader: Any = None  # a rosbags reader (a bag read whole), None for a scan
    scanned: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)  # conn id -> (t_ns, raw)
    damage: dict | None = None

    def messages(self, connections: list[Any]) -> Iterator[tuple[Any, int, bytes]]:
        if self.reader is not None:
            yield from self.reader.messages(connections=connections)
            return
        for c in connections:
            for t, raw in self.scanned.get(c.id, []):
                yield c, t, raw

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        if self.is2:
            return self.typestore.deserialize_cdr(raw, msgtype)
        return self.typestore.deserialize_ros1(raw, msgtype)

    def close(self) -> None:
        """Close the rosbags reader, once (a scanned bag holds no file open)."""
        reader, self.reader = self.reader, None
        if reader is not None:
            reader.close()


@functools.lru_cache(maxsize=8)
def _typestore(definitions: tuple[tuple[str, str, str], ...]) -> Any:
    """A type store with ``(msgtype, format, text)`` definitions registered; () -> ROS 2 Humble's."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    if not definitions:
        return get_typestore(Stores.ROS2_HUMBLE)
    typs: dict = {}
    for msgtype, fmt, text in definitions:
        if fmt == "MSG":
            typs.update(get_types_from_msg(text, msgtype))
        elif text.startswith("=" * 80 + "\nIDL: "):
            for block in text.split("=" * 80 + "\n")[1:]:
                typs.update(get_types_from_idl(block.split("\n", 1)[1]))
        else:
            typs.update(get_types_from_idl(text))
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    return store


def _store_for(connections: list[Any]) -> Any:
    """The cached type store of rosbags connections' embedded definitions."""
    return _typestore(tuple(sorted({(c.msgtype, c.msgdef.format.name, c.msgdef.data) for c in connections
                                    if c.msgdef.format.name != "NONE"})))


def open_bag(path: Path, failed: Exception | None = None) -> Bag:
    """Open ``path`` (a ``.bag`` file or a ROS 2 bag folder); module docstring for cut bags.

    ``failed``: the error of a first read of the whole bag that failed part way; the bag is then
    scanned at once.
    """
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag2 import Reader as Reader2

    is2 = path.suffix != ".bag"
    try:
        if failed is not None:
            raise failed
        reader = Reader2(path) if is2 else Reader1(path)
        reader.open()
    except Exception as e:  # noqa: BLE001 - rosbags raises many kinds on a damaged bag
        reason = " ".join(str(e).split())[:160] or type(e).__name__
        bag = _scan_sqlite(path, reason) if is2 else _scan_ros1(path, reason)
        if bag is None:
            raise InputError(f"{path}: not a readable ROS bag ({type(e).__name__}: {reason})") from None
        return bag
    try:
        store = _store_for(reader.connections)
    except Exception as e:  # noqa: BLE001 - a message definition that does not parse
        reader.close()
        raise InputError(f"{path}: message definitions do not parse ({' '.join(str(e).split())[:160]})") from None
    return Bag(list(reader.connections), is2, store, reader=reader)


def _records(buf: io.BytesIO, end: int) -> Iterator[tuple[Any, bytes, int, bool]]:
    """``(header, data, end offset, complete)`` of each record; the last may be cut (the data there is)."""
    from rosbags.rosbag1.reader import Header, ReaderError, read_uint32

    while buf.tell() < end:
        try:
            header = Header.read(buf)
            size = read_uint32(buf)
        except ReaderError:
            return
        data = buf.read(size)
        yield header, data, buf.tell(), len(data) == size
        if len(data) != size:
            return


def _scan_ros1(path: Path, reason: str) -> Bag | None:
    """The records of a ROS 1 bag in file order (module docstring); None when none is usable."""
    from rosbags.rosbag1.reader import decompressors

    try:
        data = path.read_bytes()
    except OSError:
        return None
    if not data.startswith(ROS1_MAGIC):
        return None
    conns: dict[int, Topic] = {}
    scanned: dict[int, list[tuple[int, bytes]]] = {}
    buf = io.BytesIO(data)
    buf.seek(len(ROS1_MAGIC))
    parsed = buf.tell()
    try:
        for header, body, end, complete in _records(buf, len(data)):
            op = header.get_uint8("op")
            if op == _OP_CHUNK and header.get_string("compression") == "none":
                parsed = end - len(body) + _chunk_records(body, conns, scanned)
            elif op == _OP_CHUNK and complete:
                _chunk_records(decompressors[header.get_string("compression")](body), conns, scanned)
                parsed = end
            elif complete:
                _record(op, header, body, conns, scanned)
                parsed = end
    except Exception:  # noqa: BLE001 - a damaged record ends the scan; what came before is kept
        pass
    return _scanned_bag(path, conns, scanned, reason, parsed, len(data))


def _chunk_records(chunk: bytes, conns: dict, scanned: dict) -> int:
    """Records of one uncompressed chunk into ``conns``/``scanned``; the bytes of it parsed."""
    done = 0
    for header, body, end, complete in _records(io.BytesIO(chunk), len(chunk)):
        if not complete:
            break
        _record(header.get_uint8("op"), header, body, conns, scanned)
        done = end
    return done


def _record(op: int, header: Any, body: bytes, conns: dict, scanned: dict) -> None:
    from rosbags.rosbag1.reader import Header
    from rosbags.typesys.msg import normalize_msgtype

    if op == _OP_CONNECTION:
        cid = header.get_uint32("conn")
        if cid not in conns:
            info = Header.read(io.BytesIO(len(body).to_bytes(4, "little") + body))
            conns[cid] = Topic(cid, header.get_string("topic"), normalize_msgtype(info.get_string("type")),
                               info.get_string("message_definition"))
    elif op == _OP_MSGDATA:
        scanned.setdefault(header.get_uint32("conn"), []).append((header.get_time("time"), body))


def _scanned_bag(path: Path, conns: dict, scanned: dict, reason: str, parsed: int | None, total: int) -> Bag | None:
    """The :class:`Bag` of a scan, without topics that kept no message; None when nothing is left."""
    conns = {k: c for k, c in conns.items() if scanned.get(k)}
    if not conns:
        return None
    try:
        store = _typestore(tuple(sorted({(c.msgtype, "MSG", c.msgdef) for c in conns.values() if c.msgdef})))
    except Exception:  # noqa: BLE001 - definitions cut or damaged: nothing decodable
        return None
    damage = {"reason": reason, "bytes_read": parsed, "bytes_total": total}
    return Bag(sorted(conns.values(), key=lambda c: c.id), path.suffix != ".bag", store, scanned=scanned, damage=damage)


def _sqlite_image(db: Path) -> tuple[bytes, int]:
    """The database's bytes, zero-padded to the size its header declares (sqlite refuses a file
    shorter than that), and the declared size."""
    data = db.read_bytes()
    if len(data) < 100 or not data.startswith(b"SQLite format 3\x00"):
        return data, len(data)
    page = int.from_bytes(data[16:18], "big")
    page = 65536 if page == 1 else page
    declared = page * int.from_bytes(data[28:32], "big")
    return (data + bytes(declared - len(data)) if 0 < declared - len(data) < 2**31 else data), max(declared, len(data))


def _scan_sqlite(path: Path, reason: str) -> Bag | None:
    """The rows of a ROS 2 sqlite3 bag's ``messages`` table in row order (module docstring)."""
    dbs = sorted(path.glob("*.db3")) if path.is_dir() else []
    if len(dbs) != 1:
        return None
    conns: dict[int, Topic] = {}
    scanned: dict[int, list[tuple[int, bytes]]] = {}
    try:
        image, declared = _sqlite_image(dbs[0])
        con = sqlite3.connect(":memory:")
        con.deserialize(image)
    except (OSError, sqlite3.Error, OverflowError, MemoryError):
        return None
    try:
        for tid, name, msgtype in con.execute("SELECT id, name, type FROM topics"):
            conns[int(tid)] = Topic(int(tid), str(name), str(msgtype))
        for tid, t, raw in con.execute("SELECT topic_id, timestamp, data FROM messages"):
            scanned.setdefault(int(tid), []).append((int(t), bytes(raw)))
    except (sqlite3.Error, TypeError, ValueError, OverflowError):
        pass  # rows up to the first damaged page are kept
    finally:
        con.close()
    return _scanned_bag(path, conns, scanned, reason, dbs[0].stat().st_size, declared)
