"""ROS 1 ``.bag`` and ROS 2 bags (sqlite3, mcap) -> :class:`Dataset`, through ``rosbags`` (no ROS needed).

Messages (header stamps are the sample times; docs/design.md section 9):

* ``sensor_msgs/Imu`` -> imu (``angular_velocity`` [rad/s], ``linear_acceleration`` [m/s^2]);
* ``sensor_msgs/MagneticField`` -> mag, tesla -> uT;
* ``sensor_msgs/Range`` -> range (NaN/inf = no echo, REP 117); ``min_range``/``max_range`` of the
  first message become ``calib.range_min_m``/``range_max_m`` unless ``calib`` is given;
* ``sensor_msgs/Image`` (mono8/8UC1, mono16/16UC1 >> 8, rgb8/bgr8 -> grey) -> in-memory frames;
  ``sensor_msgs/CompressedImage`` -> the encoded bytes written to ``image_dir`` (paths; decoding is
  the VO's, the only user of cv2), skipped with a warning when no ``image_dir`` is given;
* ``geometry_msgs/PoseStamped``, ``PoseWithCovarianceStamped``, ``nav_msgs/Odometry`` -> vo (camera
  pose in V, VO units) or truth (body pose in W; Odometry's twist, in the child frame, is rotated
  into W). A VO map segment is the integer after ``_map_`` in ``header.frame_id`` when every
  message has one, else each new ``frame_id`` starts a segment. VO ``t_arrival_s`` is the bag's
  record time when that differs from the header stamp.

Topics are found by message type when exactly one topic has it (pose topics: names with
``truth``/``gt``/``vicon``/``leica``/``mocap`` go to truth, the others to vo); otherwise an
:class:`InputError` names the candidates. ``topics={"vo": "/odom"}`` picks a topic for a stream
(``uavpose run --topic /odom=vo``), ``topics={"images": None}`` skips a stream, ``skip_topics``
leaves topics out by name (``--skip-topic``). Message decoding failures and bad values count as
malformed rows (:mod:`uavpose.io.table` policy). A topic other than the IMU's that is unusable by that
policy (no messages, all or too many invalid: zero quaternions, NaN, undecodable) or fails its
checks is skipped with one warning naming it and why (``meta["topics_skipped"]``); the run goes
on with the rest. The IMU topic is required: an unusable one is an error.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..dataset import Calibration, Dataset, check_range_limits
from ..errors import InputError
from ..geometry import quats_to_rots
from .assemble import NsStreams, build_dataset, read_optional
from .checks import check_acc, check_gyro, check_mag
from .rosbag_open import open_bag
from .table import ReadReport, Table, finish

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped",
              "nav_msgs/msg/Odometry")
STREAM_TYPES = {
    "imu": ("sensor_msgs/msg/Imu",),
    "mag": ("sensor_msgs/msg/MagneticField",),
    "range": ("sensor_msgs/msg/Range",),
    "images": ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"),
    "vo": POSE_TYPES,
    "truth": POSE_TYPES,
}
log = logging.getLogger(__name__)
_TRUTH_TOKENS = {"gt", "truth", "groundtruth", "vicon", "leica", "mocap", "optitrack"}
_SEGMENT_RE = re.compile(r"_map_(\d+)$")


def _is_truth_topic(topic: str) -> bool:
    tokens = set(re.split(r"[/_\-.]+", topic.lower()))
    return bool(tokens & _TRUTH_TOKENS) or "ground_truth" in topic.lower()


def select_topics(conns: dict[str, str], topics: dict[str, str | None] | None, path: Any) -> dict[str, str | None]:
    """Stream -> topic (None = absent) from ``conns`` (topic -> msgtype) and the user's choices."""
    chosen: dict[str, str | None] = {}
    for stream, types in STREAM_TYPES.items():
        if topics and stream in topics:
            topic = topics[stream]
            if topic is not None and topic not in conns:
                raise InputError(f"{path}: topic {topic!r} for {stream} not in the bag (have {', '.join(sorted(conns))})")
            if topic is not None and conns[topic] not in types:
                raise InputError(f"{path}: topic {topic!r} is {conns[topic]}, not one of {', '.join(types)}")
            chosen[stream] = topic
            continue
        cands = sorted(t for t, m in conns.items() if m in types and t not in (topics or {}).values())
        if stream in ("vo", "truth"):
            cands = [t for t in cands if _is_truth_topic(t) == (stream == "truth")]
        if len(cands) > 1:
            raise InputError(f"{path}: several {stream} topics ({', '.join(cands)}); choose one with topics={{'{stream}': ...}}")
        chosen[stream] = cands[0] if cands else None
    if chosen["imu"] is None:
        raise InputError(f"{path}: no sensor_msgs/Imu topic (the IMU stream is required)")
    return chosen


def _first_line(e: Exception) -> str:
    """The start of an exception's message, on one line (yaml and sqlite errors span several)."""
    return " ".join(str(e).split())[:160]


def _stamp(msg: Any) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _vec(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _quat_wxyz(q: Any) -> list[float]:
    return [float(q.w), float(q.x), float(q.y), float(q.z)]


def _dec_imu(msg: Any) -> tuple[list[float], Any]:
    return _vec(msg.angular_velocity) + _vec(msg.linear_acceleration), None


def _dec_mag(msg: Any) -> tuple[list[float], Any]:
    return [1e6 * x for x in _vec(msg.magnetic_field)], None


def _dec_range(msg: Any) -> tuple[list[float], Any]:
    r = float(msg.range)
    return [r if np.isfinite(r) else np.nan], (float(msg.min_range), float(msg.max_range))


def _dec_pose(msg: Any) -> tuple[list[float], Any]:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    vel = _vec(msg.twist.twist.linear) if hasattr(msg, "twist") else [np.nan] * 3
    q = _quat_wxyz(pose.orientation)
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise ValueError(f"quaternion {np.round(q, 3).tolist()} is not unit")
    return _vec(pose.position) + _quat_wxyz(pose.orientation) + vel, str(msg.header.frame_id)


def _dec_image(msg: Any) -> tuple[list[float], Any]:
    if hasattr(msg, "format"):
        return [], ("compressed", str(msg.format), bytes(msg.data))
    h, w, step, enc = int(msg.height), int(msg.width), int(msg.step), str(msg.encoding).lower()
    buf = np.asarray(msg.data, dtype=np.uint8)
    rows = buf[: h * step].reshape(h, step)
    if enc in ("mono8", "8uc1"):
        return [], rows[:, :w].copy()
    if enc in ("mono16", "16uc1"):
        px = rows[:, : 2 * w].copy().view(">u2" if msg.is_bigendian else "<u2")
        return [], (px >> 8).astype(np.uint8)
    if enc in ("rgb8", "bgr8"):
        c = rows[:, : 3 * w].reshape(h, w, 3).astype(float)
        r, b = (c[..., 0], c[..., 2]) if enc == "rgb8" else (c[..., 2], c[..., 0])
        return [], np.clip(np.round(0.299 * r + 0.587 * c[..., 1] + 0.114 * b), 0, 255).astype(np.uint8)
    raise ValueError(f"unsupported image encoding {enc!r}")


def _collect(reader: Any, conn: Any, decode: Callable, width: int, source: str, nan_ok: tuple = ()) -> tuple[Table, list, dict]:
    """Decode every message of ``conn`` into a finished :class:`Table`; extras by row index."""
    rep = ReadReport(row_word="message")
    t_ns, vals, lines, extras, rec = [], [], [], [], {}
    for k, (_, rec_ns, raw) in enumerate(reader.messages(connections=[conn]), start=1):
        rep.rows += 1
        try:
            msg = reader.deserialize(raw, conn.msgtype)
            t = _stamp(msg)
            v, extra = decode(msg)
        except Exception as e:  # noqa: BLE001 - any decoding failure of one message is a malformed row
            rep.malformed += 1
            rep.note(k, f"cannot decode ({type(e).__name__}: {_first_line(e)[:60]})" if isinstance(e, ValueError)
                     else f"cannot decode ({type(e).__name__})")
            continue
        if not all(np.isfinite(x) or j in nan_ok for j, x in enumerate(v[:width])):
            rep.malformed += 1
            rep.note(k, "non-finite value")
            continue
        t_ns.append(t)
        vals.append(v + [float(len(extras))])
        lines.append(k)
        extras.append(extra)
        rec[len(extras) - 1] = int(rec_ns)
    arr = np.array(vals, dtype=float) if vals else np.zeros((0, width + 1))  # none decoded: finish says so
    tab = Table(Path(source), [], [], [], np.array(t_ns, np.int64), arr, np.array(lines, np.int64), rep)
    tab = finish(tab, source.split(" topic ")[-1])
    return tab, extras, rec


def read_bag(path: str | Path, topics: dict[str, str | None] | None = None, vo_topic: str | None = None,
             gt_topic: str | None = None, calib: Calibration | None = None,
             image_dir: str | Path | None = None, skip_topics: tuple[str, ...] = ()) -> Dataset:
    """Read a ROS 1 or ROS 2 bag into a :class:`Dataset` (module docstring for the rules)."""
    path = Path(path)
    topics = dict(topics or {}) | {"_skip": tuple(skip_topics)}
    if vo_topic is not None:
        topics["vo"] = vo_topic
    if gt_topic is not None:
        topics["truth"] = gt_topic
    reader, (chosen, s, range_limits, skipped) = _read_or_scan(path, topics, image_dir)
    if calib is None:
        calib = Calibration(**({"range_min_m": range_limits[0], "range_max_m": range_limits[1]} if range_limits else {}))
    dropped = chosen.pop("_skipped", {})
    meta = {"source": str(path), "format": "rosbag", "topics": chosen, "simulated": False}
    if dropped:
        meta["topics_skipped"] = dropped
    if skipped:
        meta["images_skipped"] = skipped
    if reader.damage is not None:
        meta |= {"file_corrupt": True, "file_truncated": reader.damage}
        _warn_damaged(path, reader.damage, s.reports)
    return build_dataset(s, calib, path.stem if path.suffix == ".bag" else path.name, meta, source=str(path))


def _read_or_scan(path: Path, topics: dict, image_dir: Any) -> tuple[Any, tuple]:
    """(the closed bag, (topics chosen, streams, range limits, images skipped)); a bag that opens
    but fails part way is read again by a scan (:mod:`uavpose.io.rosbag_open`)."""
    reader = open_bag(path)
    try:
        try:
            return reader, _read_opened(reader, path, topics, image_dir)
        except InputError:
            raise
        except Exception as e:  # noqa: BLE001 - rosbags raises many kinds part way through a damaged bag
            if reader.damage is not None:
                raise
            reader.close()
            reader = open_bag(path, failed=e)
            return reader, _read_opened(reader, path, topics, image_dir)
    except InputError:
        raise
    except Exception as e:  # noqa: BLE001 - a bag that fails while reading
        raise InputError(f"{path}: cannot read the bag ({type(e).__name__}: {_first_line(e)})") from e
    finally:
        reader.close()


def _read_opened(reader: Any, path: Path, topics: dict, image_dir: Any) -> tuple:
    topics = dict(topics)
    skip = set(topics.pop("_skip", ()))
    conns = {c.topic: c for c in reader.connections}
    unknown = sorted(skip - set(conns))
    if unknown:
        raise InputError(f"{path}: --skip-topic {', '.join(unknown)}: not in the bag (have {', '.join(sorted(conns))})")
    conns = {t: c for t, c in conns.items() if t not in skip}
    chosen = select_topics({t: c.msgtype for t, c in conns.items()}, topics, path)
    return (chosen, *_read_streams(reader, conns, chosen, path, image_dir))


def _warn_damaged(path: Path, damage: dict, reports: dict) -> None:
    """A bag read by a scan: say so, with the bytes parsed and the messages used per stream."""
    read, total = damage["bytes_read"], damage["bytes_total"]
    how = f"{read} of {total} bytes parsed" if read is not None else f"{total} bytes, rows read up to the damage"
    per = ", ".join(f"{k} {r['used']}" for k, r in reports.items())
    log.warning("%s: truncated or corrupt bag (%s); read as far as it parses: %s; "
                                        "messages used: %s", path, damage["reason"], how, per)


def _read_streams(reader: Any, conns: dict, chosen: dict, path: Path, image_dir: Any) -> tuple[NsStreams, Any, int]:
    """The IMU (required), then each optional stream through :func:`uavpose.io.assemble.read_optional` (a topic it cannot
    use is skipped, its stream absent, named in ``chosen["_skipped"]``)."""
    s = NsStreams()
    range_limits = None
    skipped = 0

    def src(stream: str) -> str:
        return f"{path} topic {chosen[stream]}"

    tab, _, _ = _collect(reader, conns[chosen["imu"]], _dec_imu, 6, src("imu"))
    check_gyro(tab.values[:, 0:3], [], src("imu"))
    check_acc(tab.values[:, 3:6], [], src("imu"))
    s.imu = {"t_ns": tab.t_ns, "gyro_rad_s": tab.values[:, 0:3], "acc_m_s2": tab.values[:, 3:6]}
    s.reports["imu"] = tab.report.as_dict()
    def read_mag() -> None:
        tab, _, _ = _collect(reader, conns[chosen["mag"]], _dec_mag, 3, src("mag"))
        check_mag(tab.values[:, 0:3], src("mag"))
        s.mag = {"t_ns": tab.t_ns, "field_B": tab.values[:, 0:3]}
        s.reports["mag"] = tab.report.as_dict()

    def read_range() -> None:
        nonlocal range_limits
        tab, extras, _ = _collect(reader, conns[chosen["range"]], _dec_range, 1, src("range"), nan_ok=(0,))
        limits = extras[int(tab.values[0, 1])]
        check_range_limits(limits[0], limits[1], f"{src('range')}: min_range, max_range")
        s.range = {"t_ns": tab.t_ns, "range_m": tab.values[:, 0]}
        range_limits = limits
        s.reports["range"] = tab.report.as_dict()

    def read_pose(stream: str) -> Callable[[], None]:
        def read() -> None:
            tab, extras, rec = _collect(reader, conns[chosen[stream]], _dec_pose, 7, src(stream))
            setattr(s, stream, _pose_stream(stream, tab, extras, rec))
            s.reports[stream] = tab.report.as_dict()
        return read

    def read_images() -> None:
        nonlocal skipped
        tab, extras, _ = _collect(reader, conns[chosen["images"]], _dec_image, 0, src("images"))
        idx = tab.values[:, 0].astype(int).tolist()
        kept = [extras[k] for k in idx]
        if kept and isinstance(kept[0], tuple):
            if image_dir is None:
                skipped = len(kept)
                log.warning("%s: %d compressed images skipped (no image_dir given)", src("images"), skipped)
            else:
                s.images = {"t_ns": tab.t_ns, "paths": _store_compressed(Path(image_dir), tab.t_ns, kept)}
        else:
            s.images = {"t_ns": tab.t_ns, "frames": kept}
        s.reports["images"] = tab.report.as_dict()

    for stream, read in (("mag", read_mag), ("range", read_range), ("vo", read_pose("vo")),
                         ("truth", read_pose("truth")), ("images", read_images)):
        if chosen[stream] and not read_optional(path, chosen[stream], stream, read, chosen.setdefault("_skipped", {})):
            chosen[stream] = None
    return s, range_limits, skipped


def _pose_stream(stream: str, tab: Table, frame_ids: list, rec: dict) -> dict:
    v = tab.values
    idx = v[:, -1].astype(int).tolist()
    if stream == "truth":
        out = {"t_ns": tab.t_ns, "p_WB": v[:, 0:3], "q_WB": v[:, 3:7]}
        if np.isfinite(v[:, 7:10]).all():
            out["v_WB"] = np.einsum("nij,nj->ni", quats_to_rots(v[:, 3:7]), v[:, 7:10])
        return out
    ids = [frame_ids[k] for k in idx]
    out = {"t_ns": tab.t_ns, "p_VC": v[:, 0:3], "q_VC": v[:, 3:7], "segment": _segments(ids)}
    rec_ns = np.array([rec[k] for k in idx], dtype=np.int64)
    if len(rec_ns) and (rec_ns != tab.t_ns).any():
        out["t_arrival_ns"] = rec_ns
    return out


def _segments(frame_ids: list[str]) -> np.ndarray:
    m = [_SEGMENT_RE.search(f) for f in frame_ids]
    if all(m):
        return np.array([int(x.group(1)) for x in m], dtype=np.int64)
    seen: dict[str, int] = {}
    return np.array([seen.setdefault(f, len(seen)) for f in frame_ids], dtype=np.int64)


def _store_compressed(folder: Path, t_ns: np.ndarray, items: list) -> tuple[str, ...]:
    from .atomic import atomic_write_bytes

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for t, (_, fmt, data) in zip(t_ns.tolist(), items):
        ext = ".png" if "png" in fmt.lower() else ".jpg"
        p = folder / f"{t}{ext}"
        atomic_write_bytes(p, data)
        paths.append(str(p))
    return tuple(paths)
