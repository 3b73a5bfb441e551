"""Unit checks shared by the readers: a file in the wrong unit is an error, never a silent mistake.

Rules (documented here once; the readers call these functions):

* **Gyro** must be rad/s. A header unit containing ``deg`` is an error. Without one, the 99th
  percentile of ``|omega|`` above ``GYRO_MAX_RAD_S`` (35 rad/s, about 2000 deg/s, the full scale
  of MEMS gyros) means the values cannot be rad/s (deg/s read as rad/s). Data at rest in deg/s is
  not detectable by magnitude; the header rule is the one that catches it.
* **Accelerometer** must be m/s^2. A header unit ``g`` is an error. The median ``|f|`` of a flight
  is near g; outside ``[ACC_MEDIAN_MIN, ACC_MEDIAN_MAX]`` m/s^2 the unit is wrong (``~1`` means g).
* **Magnetometer** is converted to uT from the header unit (T, mT, uT, nT, G/Ga/gauss, mG); no
  unit means uT. A median ``|m|`` outside ``[MAG_MEDIAN_MIN_UT, MAG_MEDIAN_MAX_UT]`` after the
  conversion is an error (the Earth's field is 25-65 uT).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

GYRO_MAX_RAD_S = 35.0  # largest plausible angular rate, ~2000 deg/s [rad/s]
ACC_MEDIAN_MIN = 2.0  # smallest plausible median specific force of a recording [m/s^2]
ACC_MEDIAN_MAX = 50.0  # largest plausible median specific force [m/s^2]
MAG_MEDIAN_MIN_UT = 1.0  # smallest plausible median field magnitude [uT]
MAG_MEDIAN_MAX_UT = 2000.0  # largest plausible median field magnitude [uT]

_MAG_FACTORS_TO_UT = {
    "t": 1e6, "tesla": 1e6, "mt": 1e3, "ut": 1.0, "µt": 1.0, "μt": 1.0, "microtesla": 1.0,
    "nt": 1e-3, "g": 100.0, "ga": 100.0, "gauss": 100.0, "mg": 0.1, "mga": 0.1, "milligauss": 0.1,
}


def check_gyro(gyro_rad_s: np.ndarray, units: list[str], source: str) -> None:
    """Raise when the header or the magnitudes say the gyro is not in rad/s."""
    for u in units:
        if "deg" in u.lower() or "°" in u:
            raise InputError(f"{source}: gyro unit [{u}] is not rad/s")
    if len(gyro_rad_s):
        p99 = float(np.percentile(np.linalg.norm(gyro_rad_s, axis=1), 99))
        if p99 > GYRO_MAX_RAD_S:
            raise InputError(f"{source}: gyro 99th-percentile rate {p99:.1f} is implausible for rad/s "
                             f"(> {GYRO_MAX_RAD_S} rad/s; deg/s?)")


def check_acc(acc_m_s2: np.ndarray, units: list[str], source: str) -> None:
    """Raise when the header or the median magnitude say the accelerometer is not in m/s^2."""
    for u in units:
        if u.strip().lower() in ("g", "g0", "gee"):
            raise InputError(f"{source}: accelerometer unit [{u}] is not m/s^2")
    if len(acc_m_s2):
        med = float(np.median(np.linalg.norm(acc_m_s2, axis=1)))
        if not ACC_MEDIAN_MIN <= med <= ACC_MEDIAN_MAX:
            raise InputError(f"{source}: median specific force {med:.3g} is implausible for m/s^2 "
                             f"(expected about 9.8; in g?)")


def mag_factor_to_ut(unit: str, source: str) -> float:
    """Factor taking magnetometer values in ``unit`` to uT; '' means uT."""
    key = unit.strip().lower().replace(" ", "")
    if not key:
        return 1.0
    if key not in _MAG_FACTORS_TO_UT:
        raise InputError(f"{source}: unknown magnetometer unit [{unit}]")
    return _MAG_FACTORS_TO_UT[key]


def check_mag(field_uT: np.ndarray, source: str) -> None:
    """Raise when the field magnitude after the unit conversion is not a plausible Earth field."""
    if len(field_uT):
        med = float(np.median(np.linalg.norm(field_uT, axis=1)))
        if not MAG_MEDIAN_MIN_UT <= med <= MAG_MEDIAN_MAX_UT:
            raise InputError(f"{source}: median magnetic field {med:.3g} uT is implausible "
                             f"(Earth ~25-65 uT); wrong unit?")


def unit_quaternion_rows(q: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Mask of rows whose quaternion norm is off unity by more than ``tol`` (malformed rows)."""
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    return np.abs(np.linalg.norm(q, axis=1) - 1.0) > tol


def count_gaps(t_ns: np.ndarray, max_periods: float = 4.0) -> tuple[int, int, float]:
    """Steps longer than ``max_periods`` nominal (median) periods: (count, index of the longest, its dt [s])."""
    if len(t_ns) < 3:
        return 0, 0, 0.0
    dt = np.diff(t_ns)
    nominal = float(np.median(dt))
    long = dt > max_periods * nominal
    i = int(np.argmax(dt))
    return int(long.sum()), i + 1, float(dt[i]) * 1e-9
