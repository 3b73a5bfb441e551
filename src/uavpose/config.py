"""The typed config tree of the estimator: frozen dataclasses with units, loaded from YAML and
written back resolved with every run (docs/design.md section 9).

``to_dict`` / ``from_dict`` work for any tree of frozen dataclasses (the simulator's config uses
them too). Unknown keys and wrongly typed values are a :class:`ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from .errors import ConfigError

T = TypeVar("T")


def _one_of(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{name}: expected {' or '.join(repr(c) for c in choices)}, got {value!r}")


def _check(obj: Any, section: str, positive: tuple[str, ...] = (), non_negative: tuple[str, ...] = (),
           fraction: tuple[str, ...] = ()) -> None:
    """Refuse, by name, a value that cannot work: ``positive`` > 0, ``non_negative`` >= 0 (each
    element of a tuple too), ``fraction`` strictly between 0 and 1. NaN fails every test."""
    for names, ok, want in ((positive, lambda v: v > 0.0, "> 0"), (non_negative, lambda v: v >= 0.0, ">= 0"),
                            (fraction, lambda v: 0.0 < v < 1.0, "in (0, 1)")):
        for name in names:
            value = getattr(obj, name)
            values = value if isinstance(value, tuple) else (value,)
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and ok(v) for v in values):
                raise ConfigError(f"{section}.{name}: expected {want}, got {value!r}")


@dataclass(frozen=True)
class ImuConfig:
    """IMU noise as the filter models it (Kalibr names; docs/design.md 3.1). Defaults: Xsens MTi-300
    datasheet (MTi 100-series): gyro 0.01 deg/s/sqrt(Hz), in-run bias 10 deg/h; accelerometer
    60 ug/sqrt(Hz), in-run bias 15 ug. Random walks chosen so the bias wanders by about the in-run
    stability over ~100 s (sigma_b = stability / sqrt(100 s))."""

    accelerometer_noise_density: float = 60e-6 * 9.80665  # [m/s^2/sqrt(Hz)]
    accelerometer_random_walk: float = 15e-6 * 9.80665 / 10.0  # [m/s^3/sqrt(Hz)]
    gyroscope_noise_density: float = math.radians(0.01)  # [rad/s/sqrt(Hz)]
    gyroscope_random_walk: float = math.radians(10.0 / 3600.0) / 10.0  # [rad/s^2/sqrt(Hz)]
    rate_hz: float = 200.0  # nominal sample rate [Hz]
    max_gap_periods: float = 4.0  # a step longer than this many periods marks imu_gap
    # Beyond these no UAV IMU measures (the largest MEMS full scales: 2000 deg/s, 32 g): such a
    # sample is corrupt, and is skipped and counted rather than integrated [rad/s], [m/s^2]
    gyro_range_rad_s: float = math.radians(2000.0)
    acc_range_m_s2: float = 32.0 * 9.80665


@dataclass(frozen=True)
class AlignConfig:
    """Static detection and alignment (docs/design.md section 5)."""

    window_s: float = 1.0  # sliding window length [s]
    min_static_s: float = 2.0  # shortest static run accepted [s]
    acc_std_factor: float = 5.0  # static if std(|f|) < factor * sigma_a * sqrt(rate) [-]
    gyro_mean_factor: float = 5.0  # static if mean(|w|) < factor * sigma_g * sqrt(rate) * sqrt(3) [-]
    acc_norm_tol_m_s2: float = 0.3  # static if ||f| - g| below this [m/s^2]
    gyro_mean_floor_rad_s: float = math.radians(0.5)  # lower bound on the gyro threshold [rad/s]
    acc_std_floor_m_s2: float = 0.02  # lower bound on the accelerometer threshold [m/s^2]
    mag_heading_sigma_rad: float = math.radians(1.0)  # magnetometer heading noise [rad]
    # Turn-on bias priors: the MTi 100-series 1-year bias repeatability (accelerometer 0.03 m/s^2,
    # gyro 0.2 deg/s) read as a 2-sigma bound on one turn-on; the simulator draws with the same sigmas.
    initial_ba_sigma_m_s2: float = 0.015  # prior on the accelerometer bias [m/s^2]
    initial_bg_sigma_rad_s: float = math.radians(0.1)  # prior on the gyro bias [rad/s]
    use_magnetometer: bool = True
    # Without a static window: align on the lowest-dynamics stretch of motion_window_s within the
    # first motion_search_s of data (docs/design.md 5.4), or refuse when in_motion is false.
    in_motion: bool = True
    # Still under vibration (motors running): the same tests on means over vibration_block_s, the
    # gyro's steadiness instead of its mean, a mean below max_gyro_bias_rad_s (docs/design.md 5.4).
    vibration_block_s: float = 0.1
    max_gyro_bias_rad_s: float = 0.15  # a turn-on bias beyond this is wrong units or a turn [rad/s]
    motion_window_s: float = 1.0  # window of the in-motion alignment [s]
    motion_search_s: float = 20.0  # how far into the data the in-motion window is looked for [s]
    motion_velocity_sigma_m_s: float = 1.0  # prior on the velocity at an in-motion alignment [m/s]
    motion_tilt_sigma_rad: float = math.radians(3.0)  # prior on roll and pitch at an in-motion alignment [rad]

    def __post_init__(self) -> None:
        _check(self, "align", positive=("window_s", "min_static_s", "acc_std_factor", "gyro_mean_factor",
                                        "acc_norm_tol_m_s2", "mag_heading_sigma_rad", "initial_ba_sigma_m_s2",
                                        "initial_bg_sigma_rad_s", "motion_window_s", "motion_search_s",
                                        "vibration_block_s", "max_gyro_bias_rad_s",
                                        "motion_velocity_sigma_m_s", "motion_tilt_sigma_rad"),
               non_negative=("gyro_mean_floor_rad_s", "acc_std_floor_m_s2"))
        if self.min_static_s < self.window_s:
            raise ConfigError(f"align.min_static_s: {self.min_static_s} s is shorter than align.window_s "
                              f"({self.window_s} s)")


@dataclass(frozen=True)
class ScaleConfig:
    """Monocular scale by weighted least squares (docs/design.md section 6)."""

    pair_dt_s: float = 0.5  # interval of one height-change pair [s]
    min_dh_m: float = 0.15  # smallest |range height change| used [m]
    gamma: float = 0.98  # recency weight w_i = gamma^(n-i) [-]
    min_pairs: int = 8  # pairs needed before vision is fused [-]
    max_rel_sigma: float = 0.02  # accepted when sigma/lambda below this [-]
    # > 0: once min_pairs are in and no pair has been used for this long (the climb is over, and
    # waiting gains nothing), lambda is accepted whatever its sigma and the summary says so
    # (accepted_wide), rather than never fusing the VO; later climbs refine it as before. A VO
    # that initializes late in the take-off otherwise leaves the INS alone (evidence:
    # docs/design.md 13.4). 0: by max_rel_sigma only (docs/design.md section 6) [s]
    accept_after_s: float = 3.0
    outlier_sigma: float = 4.0  # a pair further than this many residual sigmas is dropped [-]
    max_tilt_rad: float = math.radians(20.0)  # range readings beyond this tilt are not used [rad]
    # "range": the paper's h_i, range heights interpolated at the frame times. "filter": the
    # camera height of the range-aided INS at the frame times, used only between two accepted
    # range readings: the same metric source, with the IMU smoothing the sonar's 1 cm noise.
    height_source: str = "filter"
    end_frames: int = 5  # frames averaged at each end of a pair (1 = the paper's single frames) [-]
    # True: later climbs within the sonar's reach re-estimate lambda (T_WV moves with it); False:
    # lambda is the take-off's (the paper). The refit helps a VO whose error over a climb is
    # centimetres and hurts one with a metre-level slow error (evidence: docs/design.md 11.12).
    # Only with vision.scale_mode "takeoff": in "state" (the default) and with vision.vo_error_model
    # "markov" the filter refines lambda itself and this is not used.
    reestimate_in_flight: bool = True
    # vision.scale_mode "state": lambda becomes a filter state once prior_min_pairs pairs give a
    # WLS with sigma/lambda <= prior_max_rel_sigma; its prior sigma is that sigma times
    # prior_sigma_factor (a few pairs' own sigma is itself uncertain), at least prior_min_rel_sigma
    # of lambda (docs/design.md 6) [-]
    # In that mode the pairs are gated by prior_min_dh_m instead of min_dh_m: the WLS gives the
    # prior only, and with height_source "filter" a 5 cm change is several sigma of the heights [m]
    prior_min_dh_m: float = 0.05
    prior_min_pairs: int = 3
    prior_max_rel_sigma: float = 0.2
    prior_sigma_factor: float = 2.0
    prior_min_rel_sigma: float = 0.02

    def __post_init__(self) -> None:
        _check(self, "scale", positive=("pair_dt_s", "max_rel_sigma", "outlier_sigma", "max_tilt_rad",
                                        "prior_max_rel_sigma", "prior_sigma_factor", "prior_min_rel_sigma"),
               non_negative=("min_dh_m", "accept_after_s", "prior_min_dh_m"))
        if not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"scale.gamma: expected in (0, 1], got {self.gamma!r}")
        for name in ("min_pairs", "end_frames", "prior_min_pairs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"scale.{name}: expected >= 1, got {getattr(self, name)!r}")
        _one_of("scale.height_source", self.height_source, ("range", "filter"))


@dataclass(frozen=True)
class VisionConfig:
    """Visual pose measurement (docs/design.md 3.4). sigma_p is in metres after scaling."""

    sigma_p_m: float = 0.5  # position noise of a scaled VO pose [m]
    sigma_theta_rad: float = math.radians(3.0)  # attitude noise of a VO pose [rad]
    range_sigma_m: float = 0.03  # range-height measurement noise [m] (sonar noise + flat-ground error)
    use_range_height: bool = True  # fuse range height over flat ground (docs/design.md 3.5, beyond the paper)
    # A range reading is used only when the one before it was valid and within this of it (plus
    # the vertical speed times the interval): an isolated short echo (the sonar's spurious
    # returns, also beyond its reach) is never fused. 0 turns the check off. [m]
    range_consistency_m: float = 0.15
    # A range sensor whose readings repeat exactly for this long has stopped measuring (stuck);
    # its readings are not used until the value changes. 0 turns the check off. [s]
    range_stuck_s: float = 0.5
    use_mag_heading: bool = False  # fuse magnetometer heading after alignment (beyond the paper)
    # "white": the VO pose error is white with sigma_p_m / sigma_theta_rad, T_WV and lambda fixed
    # at the take-off (the paper; docs/design.md 3.4, 7). "markov": the VO's error is modelled and its
    # parts are states: T_WV (R_WV and the camera position at V's first frame, cloned there) and
    # lambda (from the take-off pairs, with their sigma), a slow position error in C (Gauss-Markov
    # in the distance travelled) and an attitude drift in C (random walk); the white
    # part is vo_white_* plus an along-track error growing with speed. Sizes: the VO's own error
    # figures (defaults: the paper-outdoor emulator's, sim/config.py VoSimConfig).
    vo_error_model: str = "white"
    # "state": lambda and T_WV are filter states from the VO segment's first frame: its attitude
    # is fused at once, its position once lambda's prior is known (scale.prior_*), lambda then
    # refined by the range and the motion (docs/design.md 6, 7). "takeoff": the paper's scale
    # phase: no VO pose fused until the take-off's WLS is accepted (scale.min_pairs,
    # max_rel_sigma), lambda then fixed (white) or a state from then on (markov).
    scale_mode: str = "state"
    # Slow position error, a second-order Gauss-Markov process in the distance travelled, sized
    # per camera axis. vo_slow_frame "camera": a process in C that turns with the camera (the
    # paper-outdoor emulator's default); "map": built up in V along the camera's axes of the
    # moment, kept in the map when the camera turns (sim VoSimConfig.slow_error_frame "map",
    # whose stationary sizes are (0.52, 0.24, 1.19) m).
    vo_slow_frame: str = "camera"
    vo_slow_sigma_C_m: tuple[float, float, float] = (0.47, 0.35, 1.00)  # x_C y_C z_C [m]
    vo_slow_length_m: float = 30.0  # its correlation length in distance travelled [m]
    vo_slow_order: int = 2  # Gauss-Markov order of the slow error: 2 smooth (as a VO's drift), 1 rough [-]
    vo_att_drift_C_rad_sqrt_s: tuple[float, float, float] = (0.00265, 0.00197, 0.00216)  # 0.152, 0.113, 0.124 deg/sqrt(s)
    # White position error in C [m]. Not the camera emulator's 5-15 mm: the filter's model of that
    # emulator's slow error, which turns with the camera, is linearized around a heading it does
    # not know to millimetres, and told "millimetres" it over-trusts the VO and diverges. Chosen
    # on validation seeds 100-109 (docs/design.md 13.6). With vo_slow_frame "map" the emulator's
    # own 5 / 5 / 15 mm are right.
    vo_white_p_C_m: tuple[float, float, float] = (0.1, 0.1, 0.1)
    vo_white_theta_C_rad: tuple[float, float, float] = (0.0620, 0.0567, 0.0473)  # 3.55, 3.25, 2.71 deg
    vo_track_white_m: float = 0.78  # white along-track error at >= vo_track_ref_speed_m_s [m]
    vo_track_ref_speed_m_s: float = 1.5  # [m/s]
    # > 0: the along-track error is a state, a Gauss-Markov process in the horizontal distance
    # travelled with this correlation length, vo_track_white_m its stationary level, driven along
    # the direction of travel (sim VoSimConfig.pos_track_length_m); 0: white, as above [m]
    vo_track_length_m: float = 0.0
    vo_track_order: int = 2  # its Gauss-Markov order [-]
    # The VO's scale drift: a random walk of the relative scale of each increment (so the error
    # it builds up is the sum of the increments' errors, as a VO's; not one lambda of the whole path).
    scale_rw_sqrt_s: float = 0.0006  # [1/sqrt(s)]
    vo_pos_drift_m_sqrt_s: float = 0.005  # isotropic random walk of the VO position [m/sqrt(s)]
    # Every VO pose gated for this long (none accepted): the VO's map has jumped (a relocalization,
    # a map reset without a new segment number), and V's origin in W is moved by the rejected
    # poses' mean position residual, rather than the VO rejected for the rest of the flight.
    # Short, so that the INS drifts little meanwhile; 0: never [s]
    vo_reset_after_s: float = 0.5
    # The camera-IMU time offset t_d (docs/design.md 3.9): a VO pose stamped t on the camera clock
    # shows the body at t + t_d on the IMU clock (Kalibr's timeshift_cam_imu, OpenVINS's and
    # VINS-Mono's td). A filter state from the first VO pose fused, with this prior [s]
    time_offset_s: float = 0.0
    # ... and this prior one-sigma; 0: not a state, every VO pose advanced by time_offset_s [s]
    time_offset_sigma_s: float = 0.05

    def __post_init__(self) -> None:
        _check(self, "vision", positive=("sigma_p_m", "sigma_theta_rad", "range_sigma_m", "vo_slow_length_m",
                                         "vo_white_p_C_m", "vo_white_theta_C_rad", "vo_track_ref_speed_m_s"),
               non_negative=("range_consistency_m", "vo_slow_sigma_C_m", "vo_att_drift_C_rad_sqrt_s",
                             "vo_track_white_m", "scale_rw_sqrt_s", "vo_pos_drift_m_sqrt_s", "vo_reset_after_s",
                             "range_stuck_s", "time_offset_sigma_s"))
        _one_of("vision.vo_slow_order", self.vo_slow_order, (1, 2))
        _one_of("vision.vo_error_model", self.vo_error_model, ("white", "markov"))
        _one_of("vision.scale_mode", self.scale_mode, ("state", "takeoff"))
        _one_of("vision.vo_slow_frame", self.vo_slow_frame, ("camera", "map"))
        if not self.vo_track_length_m >= 0.0:
            raise ConfigError(f"vision.vo_track_length_m: expected >= 0 (0: white), got {self.vo_track_length_m!r}")
        if not (isinstance(self.time_offset_s, (int, float)) and math.isfinite(self.time_offset_s)):
            raise ConfigError(f"vision.time_offset_s: expected a finite number of seconds, got {self.time_offset_s!r}")
        if self.vo_track_order not in (1, 2):
            raise ConfigError(f"vision.vo_track_order: expected 1 or 2, got {self.vo_track_order!r}")


@dataclass(frozen=True)
class FilterConfig:
    """ESKF settings (docs/design.md section 3)."""

    gravity_m_s2: float = 9.81
    gate_probability: float = 0.999  # chi-square gate of every update [-]
    snapshot_period_s: float = 1.0  # full (x, P) kept this often for consistency checks [s]
    # Streaming (uavpose.online, docs/design.md 8.1): a measurement stamped up to this long before
    # the newest IMU sample is fused at its own time (rewind and re-run); older ones are late [s]
    delay_horizon_s: float = 0.5
    checkpoint_period_s: float = 0.2  # the estimator is copied this often for the rewind (benchmarks/online_buffer.py) [s]

    def __post_init__(self) -> None:
        _check(self, "filter", positive=("gravity_m_s2", "snapshot_period_s"), fraction=("gate_probability",),
               non_negative=("delay_horizon_s", "checkpoint_period_s"))


@dataclass(frozen=True)
class StillConfig:
    """Stillness updates after the alignment (docs/design.md 5.5): a causal detector over the last
    ``window_s`` of IMU samples, relative to the alignment window's own noise floor."""

    mode: str = "auto"  # "auto": on when the position is otherwise unaided (no VO, no range); "on"; "off"
    window_s: float = 0.5  # detector window [s]
    period_s: float = 0.1  # one update per this while still [s]
    factor: float = 3.0  # still if the window's scatter is below factor x the alignment window's [-]
    acc_norm_tol_m_s2: float = 0.05  # and its mean |f| within this of the alignment window's [m/s^2]
    acc_floor_m_s2: float = 2e-3  # lower bound on the acc scatter threshold [m/s^2]
    gyro_floor_rad_s: float = 2e-4  # lower bound on the gyro scatter threshold [rad/s]
    velocity_sigma_m_s: float = 0.01  # zero-velocity noise [m/s]
    # No update while the filter's speed is above both max_speed_m_s and moving_sigmas x its sigma: the filter
    # is sure it moves (a steady cruise without vibration looks still to an IMU).
    max_speed_m_s: float = 0.5  # [m/s]
    moving_sigmas: float = 2.0  # [-]
    gyro_bias_update: bool = True  # also the zero-rate pseudo-measurement of the gyro bias

    def __post_init__(self) -> None:
        _check(self, "still", positive=("window_s", "period_s", "factor", "acc_norm_tol_m_s2", "velocity_sigma_m_s",
                                        "max_speed_m_s", "moving_sigmas"),
               non_negative=("acc_floor_m_s2", "gyro_floor_rad_s"))
        _one_of("still.mode", self.mode, ("auto", "on", "off"))


@dataclass(frozen=True)
class Config:
    """The whole estimator config."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    align: AlignConfig = field(default_factory=AlignConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    vision: VisionConfig = field(default_factory=VisionConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    still: StillConfig = field(default_factory=StillConfig)

    def __post_init__(self) -> None:
        # The filter's IMU noise, checked here and not in ImuConfig: a recording without noise
        # figures carries an ImuConfig of NaN (io.asl_write), never used as the filter's.
        _check(self.imu, "imu", positive=tuple(f.name for f in dataclasses.fields(ImuConfig)))


# ---------------------------------------------------------------- generic (de)serialisation


def to_dict(obj: Any) -> Any:
    """A plain, YAML-safe tree (dicts, lists, floats) of a dataclass tree."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return from_dict(tp, value, where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:  # tuple[float, float, float]: that many
            if len(value) != len(args):
                raise ConfigError(f"{where}: expected a list of {len(args)}, got {len(value)} value(s)")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        return tuple(_coerce(v, inner, f"{where}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], where: str = "config") -> T:
    """Build a dataclass tree from a mapping; missing keys keep their defaults."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(names)}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    return cls(**kwargs)


def load_yaml(cls: type[T], path: str | Path) -> T:
    """Read a YAML file into the dataclass tree ``cls``."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except OSError as e:
        raise ConfigError(f"{path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    try:
        return from_dict(cls, data, str(path))
    except ConfigError as e:  # a section's own check names the field, not the file
        raise ConfigError(str(e) if str(e).startswith(str(path)) else f"{path}: {e}") from None


def dump_yaml(obj: Any) -> str:
    """The resolved config as YAML text."""
    return yaml.safe_dump(to_dict(obj), sort_keys=False)
