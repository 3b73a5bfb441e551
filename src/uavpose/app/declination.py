"""The magnetic declination a run applies, and what its yaw is then referred to (docs/design.md 9.2).

W's y axis is the north the magnetometer heading is held to (docs/design.md 2): true north once a
declination ``D`` (east of true north positive) is in ``calib.mag_declination_rad``, the one place
the alignment and the heading update read it; magnetic north with ``D = 0``. The declination comes,
first that applies, from:

1. ``--declination DEG``;
2. a PX4 ULog's first 3-D GPS fix and its UTC date, through the World Magnetic Model of
   ``pygeomag`` (the model whose five-year span holds the date; the nearest one, extrapolated,
   outside all spans, and said so);
3. the recording's calibration (an ASL ``mag0/sensor.yaml`` ``declination_rad`` other than 0);
4. none: ``D = 0``, the yaw is magnetic. A ULog that holds PX4's ``EKF2_MAG_DECL`` gets a hint
   naming it (PX4 referred its own yaw to true north with it).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from dataclasses import dataclass
from pathlib import Path

from ..dataset import Dataset
from ..errors import InputError
from ..io.px4_reference import GpsFix, read_gps_site


@dataclass(frozen=True)
class Declination:
    """``declination_deg`` applied (east of true north positive), the resulting ``north``
    (``true`` or ``magnetic``), where it came from, and a ``hint`` ("" when none)."""

    declination_deg: float
    north: str
    source: str
    hint: str = ""

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def wmm_declination_deg(fix: GpsFix) -> tuple[float, str]:
    """Declination [deg] of the WMM at ``fix`` (position and UTC date), and the model's name."""
    from pygeomag import GeoMag

    if fix.utc_s is None:
        raise InputError("GPS fix without UTC time: no date for the magnetic model")
    when = dt.datetime.fromtimestamp(fix.utc_s, tz=dt.timezone.utc)
    year = when.year + (when.timetuple().tm_yday - 1) / (366.0 if when.year % 4 == 0 else 365.0)
    spans = [(2010, "WMM_2010.COF"), (2015, "WMM_2015v2.COF"), (2020, "WMM_2020.COF"), (2025, "WMM_2025.COF")]
    base = max((s for s in spans if s[0] <= year), default=spans[0])
    model = GeoMag(coefficients_file=f"wmm/{base[1]}")
    result = model.calculate(glat=fix.lat_deg, glon=fix.lon_deg, alt=fix.alt_m / 1000.0, time=year,
                             allow_date_outside_lifespan=True)
    lo, hi = model.life_span
    name = model.model + ("" if lo <= year < hi else f", extrapolated to {year:.2f} outside its span {lo:g}-{hi:g}")
    return float(result.d), name


def _from_gps(path: Path) -> tuple[Declination | None, str]:
    """The WMM declination at the ULog's first fix, or None and a hint."""
    fix, params = read_gps_site(path)
    decl = params.get("EKF2_MAG_DECL")
    hint = (f"the log's PX4 parameter EKF2_MAG_DECL is {decl:+.2f} deg (PX4's yaw is referred to true north "
            f"with it): --declination {decl:.2f} applies it") if decl is not None else ""
    if fix is None:
        return None, "no 3-D GPS fix in the log" + (f"; {hint}" if hint else "")
    try:
        d_deg, model = wmm_declination_deg(fix)
    except InputError as e:
        return None, f"{e}" + (f"; {hint}" if hint else "")
    day = dt.datetime.fromtimestamp(fix.utc_s, tz=dt.timezone.utc).date().isoformat()
    where = (f"{abs(fix.lat_deg):.5f} {'N' if fix.lat_deg >= 0 else 'S'}, {abs(fix.lon_deg):.5f} "
             f"{'E' if fix.lon_deg >= 0 else 'W'}, {fix.alt_m:.0f} m, {day}")
    return Declination(d_deg, "true", f"{model} (pygeomag) at the log's first 3-D GPS fix ({where})"), ""


def check_declination(declination_deg: float | None) -> None:
    """``--declination``, refused unless None or finite degrees in [-180, 180]."""
    if declination_deg is not None and not (math.isfinite(declination_deg) and abs(declination_deg) <= 180.0):
        raise InputError(f"--declination: expected degrees in [-180, 180], got {declination_deg}")


def resolve_declination(ds: Dataset, input_path: str | Path, declination_deg: float | None) -> Declination:
    """The declination of a run by the order of the module docstring."""
    if declination_deg is not None:
        check_declination(declination_deg)
        return Declination(float(declination_deg), "true", "--declination")
    hint = ""
    if ds.meta.get("format") == "ulog":
        found, hint = _from_gps(Path(input_path))
        if found is not None:
            return found
    if ds.calib.mag_declination_rad != 0.0:
        return Declination(math.degrees(ds.calib.mag_declination_rad), "true",
                           "the recording's calibration (mag0 declination_rad)")
    return Declination(0.0, "magnetic", "none given (no --declination, no GPS fix with a date)", hint)


def with_declination(ds: Dataset, decl: Declination) -> Dataset:
    """``ds`` with ``decl`` in its calibration (the one place the filter reads it)."""
    return dataclasses.replace(ds, calib=dataclasses.replace(ds.calib, mag_declination_rad=math.radians(decl.declination_deg)))


def yaw_reference(decl: Declination, used_magnetometer: bool) -> dict:
    """``summary.json``'s ``yaw_reference``: north ``true``, ``magnetic`` or ``none`` (no heading)."""
    if not used_magnetometer:
        return {**decl.as_dict(), "north": "none",
                "source": "no magnetometer heading at alignment: W's x is the body's x at alignment"}
    return decl.as_dict()


__all__ = ["Declination", "check_declination", "resolve_declination", "with_declination", "wmm_declination_deg", "yaw_reference"]
