"""The sensor report of ``uavpose run``: each stream found, where from, how many samples at what
measured rate over what span, in what units, and whether the filter will fuse it and why not.
Printed before the filter runs and kept in ``summary.json`` (``sensors``), with the warnings
that follow from it (no aiding of the position, a VO without a metric scale); after the run,
:func:`unused_warnings` names every stream of which more than :data:`UNUSED_FRACTION` went
unfused for a reason other than arriving before the filter started."""

from __future__ import annotations

import numpy as np

from ..aiding.still import stillness_enabled
from ..config import Config
from ..dataset import Dataset

UNUSED_FRACTION = 0.05
UNITS = {"imu": "rad/s, m/s^2", "mag": "any (direction only)", "range": "m", "vo": "VO units (scale unknown)",
         "images": "frames", "truth": "m"}


def _role(ds: Dataset, cfg: Config, name: str) -> tuple[bool, str]:
    """(fused, how or why not) of one stream."""
    if name == "imu":
        return True, "strapdown propagation"
    if name == "mag":
        use = cfg.align.use_magnetometer
        how = "heading at alignment" + (" and heading updates" if cfg.vision.use_mag_heading else "")
        return use, how if use else "not fused: align.use_magnetometer is false"
    if name == "range":
        return True, "height updates and the VO's metric scale"
    if name == "vo":
        if ds.range is None:
            return False, "not fused: no metric scale source (no range sensor for the take-off scale)"
        return True, "pose updates once the take-off scale is accepted"
    if name == "images":
        return False, "read by the VO front end only" if ds.vo is not None else "not used: no VO front end run"
    return False, "evaluation only (never fused)"


def sensor_report(ds: Dataset, cfg: Config, sources: dict) -> list[dict]:
    """One record per stream present (module docstring); times in seconds since the first IMU stamp."""
    t_imu0 = float(ds.imu.t_s[0])
    topics = ds.meta.get("topics") or {}
    rows = []
    for name in ("imu", "mag", "range", "vo", "images", "truth"):
        stream = getattr(ds, name)
        if stream is None or not len(stream):
            continue
        t = np.asarray(stream.t_s)
        dt = np.diff(t)
        fused, how = _role(ds, cfg, name)
        rows.append({"stream": name, "source": topics.get(name) or sources.get(name) or sources.get("input"),
                     "samples": int(len(t)), "rate_hz": float(1.0 / np.median(dt)) if len(dt) else None,
                     "span_s": [float(t[0] - t_imu0), float(t[-1] - t_imu0)], "units": UNITS[name],
                     "fused": fused, "role": how})
    for topic, why in (ds.meta.get("topics_skipped") or {}).items():  # unusable topics the reader left out
        rows.append({"stream": why.split(":", 1)[0], "source": topic, "samples": 0, "rate_hz": None, "span_s": None,
                     "units": None, "fused": False, "role": "skipped by the reader:" + why.split(":", 1)[-1]})
    return rows


def stillness_line(ds: Dataset, cfg: Config) -> str:
    """The stillness updates' line of the report (:mod:`uavpose.aiding.still`): on or off, and why."""
    on, why = stillness_enabled(cfg, ds.vo is not None, ds.range is not None)
    what = ("zero velocity" + (" and zero rate" if cfg.still.gyro_bias_update else "") + " wherever the IMU is still"
            if on else "off")
    return f"  zupt   stillness updates: {what} ({why})"


def format_sensor_report(rows: list[dict], extra: str | None = None) -> str:
    """The report as printed: one line per stream (and ``extra``, the stillness line)."""
    lines = ["sensors:"]
    for r in rows:
        if r["span_s"] is None:
            lines.append(f"  {r['stream']:<6} topic {r['source']}: {r['role']}")
            continue
        rate = f"{r['rate_hz']:.1f} Hz" if r["rate_hz"] else "one sample"
        lines.append(f"  {r['stream']:<6} {r['samples']:>7} samples at {rate:<10} over [{r['span_s'][0]:.2f}, "
                     f"{r['span_s'][1]:.2f}] s, {r['units']}: {'fused, ' if r['fused'] else ''}{r['role']} "
                     f"({r['source']})")
    return "\n".join(lines + ([extra] if extra else []))


def sensor_warnings(ds: Dataset) -> list[str]:
    """What the streams present say before any fusion."""
    out = []
    if ds.vo is None and ds.range is None:
        out.append("position unaided: no VO and no range sensor, so the position is the IMU's alone (stillness "
                   "updates only where the IMU shows the vehicle still, still.mode): expect it to drift by metres "
                   "within a minute of motion")
    elif ds.vo is not None and ds.range is None:
        out.append("VO without a metric scale source: no range sensor for the take-off scale, so the VO is not fused")
    return out


def unused_warnings(streams: dict, cfg: Config, waiting: dict[str, int] | None = None) -> list[str]:
    """Streams of ``summary.json``'s ``streams`` fused in flight, of which some were fused but more
    than UNUSED_FRACTION not, after the filter's start (a stream never fused has its own warning,
    :func:`uavpose.app.summary.fusion_warnings`; the magnetometer counts only with heading updates).
    ``waiting``: samples per stream that the design leaves unfused after the start (the VO poses
    of the scale phase, before the take-off scale is accepted), not counted as lost."""
    out, waiting = [], waiting or {}
    in_flight = {"range", "vo"} | ({"mag"} if cfg.vision.use_mag_heading else set())
    for name, c in streams.items():
        if name not in in_flight or not c.get("read") or not c.get("used"):
            continue
        after = c["read"] - c.get("before_filter", 0) - waiting.get(name, 0)
        lost = after - c["used"]
        if after > 0 and lost / after > UNUSED_FRACTION:
            out.append(f"{name}: {lost} of its {after} samples after the filter's start ({100 * lost / after:.1f} %) "
                       f"were not fused: {c['gated']} gated, "
                       f"{c['unused'] - c.get('before_filter', 0) - waiting.get(name, 0)} unused, "
                       f"{c['late']} late, {c['dropped']} malformed")
    return out


__all__ = ["UNITS", "UNUSED_FRACTION", "format_sensor_report", "sensor_report", "sensor_warnings", "stillness_line",
           "unused_warnings"]
