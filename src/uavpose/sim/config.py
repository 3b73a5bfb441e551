"""The simulator's config tree (docs/design.md section 12): frozen dataclasses, units in comments, every
rate and noise figure with its source.

The IMU's white-noise and random-walk densities are *imported* from the filter's
:class:`uavpose.config.ImuConfig` defaults, so the simulated noise is exactly what the filter's
``Q_c`` assumes and NEES tests mean something. ``uavpose.config.to_dict`` / ``from_dict`` work on
:class:`SimConfig`. :func:`noise_free` returns the same tree with every random error switched off.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ..config import AlignConfig, ImuConfig

_FILTER_IMU = ImuConfig()
_FILTER_ALIGN = AlignConfig()

# Camera axes in B (docs/design.md section 2): optical axis z_C along body x rotated 20 deg down,
# x_C = body right (-y_B), y_C = z_C x x_C (down and slightly back). Columns of R_BC.
_TILT = math.radians(20.0)
_C, _S = math.cos(_TILT), math.sin(_TILT)


@dataclass(frozen=True)
class ImuSimConfig:
    """IMU at 200 Hz, Xsens MTi-300 (MTi 100-series datasheet; the paper's IMU, section 5.2.1).

    Datasheet: gyro noise density 0.01 deg/s/sqrt(Hz), in-run bias stability 10 deg/h;
    accelerometer noise density 60 ug/sqrt(Hz), in-run bias stability 15 ug. The four densities
    below are the filter's own defaults (uavpose.config.ImuConfig), reused on purpose.
    Turn-on bias: the datasheet's 1-year bias repeatability (gyro 0.2 deg/s, accelerometer
    0.03 m/s^2; Xsens quotes up to 0.5 deg/s for the gyro) bounds the turn-on bias over a year;
    read as a 2-sigma bound, one turn-on is drawn per seed with sigma 0.015 m/s^2 and 0.1 deg/s,
    which is the filter's alignment prior (uavpose.config.AlignConfig initial_ba_sigma /
    initial_bg_sigma), so that prior is honest.
    """

    rate_hz: float = 200.0  # output rate [Hz] (the paper: "MTI300 ... 200 Hz")
    accelerometer_noise_density: float = _FILTER_IMU.accelerometer_noise_density  # [m/s^2/sqrt(Hz)] 60 ug/sqrt(Hz)
    accelerometer_random_walk: float = _FILTER_IMU.accelerometer_random_walk  # [m/s^3/sqrt(Hz)]
    gyroscope_noise_density: float = _FILTER_IMU.gyroscope_noise_density  # [rad/s/sqrt(Hz)] 0.01 deg/s/sqrt(Hz)
    gyroscope_random_walk: float = _FILTER_IMU.gyroscope_random_walk  # [rad/s^2/sqrt(Hz)]
    acc_turn_on_bias_sigma_m_s2: float = _FILTER_ALIGN.initial_ba_sigma_m_s2  # per axis [m/s^2] (0.015)
    gyro_turn_on_bias_sigma_rad_s: float = _FILTER_ALIGN.initial_bg_sigma_rad_s  # per axis [rad/s] (0.1 deg/s)


@dataclass(frozen=True)
class MagSimConfig:
    """Magnetometer of the MTi-300, Earth field at Changsha (where the paper was written).

    Field: WMM (approximate, epoch 2015-2020) at 28.2 N 112.9 E: total intensity about 50 uT,
    inclination about 45 deg (down), declination about -3 deg (west). Rate: the MTi outputs the
    magnetometer at up to 100 Hz. Noise: MTi 100-series datasheet magnetometer noise density
    about 0.5 mGauss/sqrt(Hz) (0.05 uT/sqrt(Hz)); we apply 0.1 uT per axis per sample as a
    documented round figure (heading noise ~0.1 / (50 cos 45 deg) rad ~ 0.16 deg per sample).
    """

    rate_hz: float = 100.0  # output rate [Hz]
    field_strength_uT: float = 50.0  # total intensity [uT]
    inclination_deg: float = 45.0  # dip, positive down [deg]
    declination_deg: float = -3.0  # east of true north positive [deg]
    noise_uT: float = 0.1  # white noise per axis per sample [uT]
    hard_iron_B_uT: tuple[float, float, float] = (0.0, 0.0, 0.0)  # constant offset in B [uT]


@dataclass(frozen=True)
class RangeSimConfig:
    """Downward ultrasonic range sensor (docs/design.md section 12).

    Class: MaxBotix MB1240 XL-MaxSonar-EZ4 (datasheet: 20 cm to 765 cm, 1 cm resolution, ~10 Hz)
    and HC-SR04 (datasheet: 2 cm to 400 cm, ~3 mm, >= 60 ms measurement cycle). We use 20 Hz,
    0.2-6 m (docs/design.md 12), 1 cm Gaussian noise (the MB1240's resolution). Dropouts (no echo)
    2 % and spurious short echoes 1 % (reading uniform between the minimum and the true range) are
    documented round figures for outdoor sonar. Beyond 30 deg of tilt the flat-ground echo is
    lost (the MB1240's narrow beam): NaN, as outside the reach.
    """

    rate_hz: float = 20.0  # [Hz]
    noise_m: float = 0.01  # Gaussian, 1 sigma [m]
    min_m: float = 0.2  # shortest valid reading [m]
    max_m: float = 6.0  # longest valid reading [m]
    dropout_probability: float = 0.02  # reading lost (NaN) [-]
    spurious_probability: float = 0.01  # short echo, uniform in [min, true] [-]
    max_tilt_deg: float = 30.0  # beam tilt from vertical beyond which no echo [deg]


# The smooth along-track error's correlation length (VoSimConfig.pos_track_length_m, the "map"
# demo's): the forward travel over which a monocular VO keeps tracking the same ground points,
# whose depth along the optical axis it resolves worst. On paper-outdoor a ground point at the
# image centre (20 deg below the horizon) leaves the image's bottom edge (20 + 27.7 deg: the
# 480 px at fy 458) after h (1/tan 20 - 1/tan 47.7) = 1.84 h of travel: 12.9 m at the flight's
# mean 7.0 m above the ground (seed 0, cruise). Taken from the geometry, not from the fusion.
TRACK_LENGTH_M = 13.0


@dataclass(frozen=True)
class VoSimConfig:
    """VO emulator at 25 Hz, sized from the paper's ORB-SLAM row of Table 2 (never from fusion).

    Target (VO alone, scaled by the true lambda, put in W by the true T_WV, over the flight after
    take-off): RMSE x 0.473 m, y 1.167 m, roll 2.943 deg, pitch 3.799 deg, yaw 3.384 deg.

    Why mostly white attitude error: a 3.4 deg heading *drift* would move the end of a 150 m path
    by ~9 m, yet the paper's position RMSE is ~1.2 m, so most of the attitude error is frame-to-
    frame jitter; white noise carries ~88 % of the attitude variance, a slow random walk ~12 %.
    Per camera axis (right perturbation R_VC Exp(d)): body pitch ~ -x_C; body roll and yaw mix
    z_C and y_C by the 20 deg tilt (roll^2 = c^2 z^2 + s^2 y^2, yaw^2 = s^2 z^2 + c^2 y^2), giving
    totals x_C 3.80, y_C 3.45, z_C 2.87 deg; the split and sizes were then trimmed with
    vo_alone_rmse on paper-outdoor (figures below).

    Position error: (a) small white noise in C, 3x larger along the optical axis (monocular depth
    is least certain), ~1 cm; (b) a slow, smooth error in C (second-order Gauss-Markov in the
    distance travelled, correlation length 30 m = 20 s at the flight's 1.5 m/s, zero
    at the first frame), again largest along the optical axis: a VO drifts as it moves and holds
    still while hovering (drift is quoted per metre of path, as in KITTI's and TUM's RPE), so the
    2.6 m take-off carries little of it; (c) a small isotropic random walk in V; (d) a random walk
    in log-scale applied to each increment (scale drift, along the direction of travel); (e)
    white noise along the horizontal direction of travel, full at >= 1.5 m/s and zero while
    hovering or climbing (a forward-moving camera resolves its forward translation worst: the
    focus of expansion is in the image; the take-off's vertical motion is across the optical
    axis). With ``pos_track_length_m`` > 0 (the "map" demo's) (e) is smooth instead: the same
    level, a Gauss-Markov process over that much forward travel (TRACK_LENGTH_M), kept in the map
    as the camera turns. White, it lies along the true direction of travel, which a filter knows
    only to about a degree, and the leak across the track is a product of two Gaussians no EKF
    matches (tests/app/test_demo.py); smooth, a filter carries it as a state. The first pose is exact
    (V is defined by it; ORB-SLAM outputs the identity there).
    Split between fast and slow error, from the paper itself: its fusion removed 27 % of the VO's
    y error variance (1 - (0.995/1.167)^2) and none of x (fused x 0.495 > ORB-SLAM 0.473), so
    (e) carries 27 % of the y variance (0.78 m at full speed, 0.61 m RMS over the flight) and
    (b)+(d) the rest. Not "white ~half": white jitter of the table's size in every direction
    (~1 m, 0.35 m of it vertical through the 20 deg tilt) would swamp the 0.34 m height changes
    of the take-off pairs and bias the paper's own scale estimate low (docs/design.md 12.1);
    ORB-SLAM's frame-to-frame jitter is centimetres.
    Per flight, not per ensemble (``per_flight_rms``): the paper's row is one flight's RMSE, so
    each simulated flight has the configured level of (b) and (d) and only their shapes are
    random (free draws vary far more between seeds: docs/design.md 12.1). What still varies is
    how (b) and (d), both along-track, add or cancel. (d) is 0.0006/sqrt(s) (0.7 % after 125 s,
    the size of ORB-SLAM's scale drift over ~100 m).
    x RMSE < y RMSE because the flight runs mostly north (y) with the camera looking forward:
    the optical-axis errors (b, e) and the scale drift (d) are along-track.
    Position error is NOT coupled to attitude error (a real VO's heading drift would bend its
    path; this emulator keeps the two independent so each can be sized from the table).
    Latency: 40 ms image-to-pose (ORB-SLAM tracking at 25 Hz on a small on-board computer).
    """

    rate_hz: float = 25.0  # camera / VO rate [Hz]
    scale_truth: float = 18.265  # metres per VO unit (the paper's Table 1, outdoor) [-]
    latency_s: float = 0.040  # image to pose: t_arrival_s - (t_s + time_offset_s), on the IMU clock [s]
    # The camera-IMU time offset t_d (docs/design.md 3.9): the pose of the image taken at IMU time t
    # is stamped t - time_offset_s, so a pose stamped t shows the body at t + time_offset_s [s]
    time_offset_s: float = 0.0
    start: str = "takeoff"  # VO starts at "takeoff" (start of the climb) or "zero" (t = 0)
    pos_white_C_m: tuple[float, float, float] = (0.005, 0.005, 0.015)  # x_C, y_C, z_C (optical) [m]
    pos_drift_V_m_sqrt_s: float = 0.005  # isotropic position random walk in V [m/sqrt(s)]
    pos_slow_C_m: tuple[float, float, float] = (0.44, 0.20, 1.00)  # slow error in C, RMS over a flight [m] ("camera")
    pos_slow_length_m: float = 30.0  # correlation length of the slow error, in distance travelled [m]
    pos_track_white_m: float = 0.78  # white along-track error at >= track_ref_speed [m]
    track_ref_speed_m_s: float = 1.5  # horizontal speed at which the along-track error is full [m/s]
    # > 0: the along-track error is not white but smooth, a second-order Gauss-Markov process in
    # the horizontal distance travelled with this correlation length and pos_track_white_m as
    # its stationary level (track_ref_speed_m_s unused); TRACK_LENGTH_M below [m]
    pos_track_length_m: float = 0.0
    log_scale_drift_sqrt_s: float = 0.0006  # random walk of ln(scale) [1/sqrt(s)] (~0.7 % after 125 s)
    att_white_C_deg: tuple[float, float, float] = (3.55, 3.25, 2.71)  # x_C, y_C, z_C [deg]
    att_drift_C_deg_sqrt_s: tuple[float, float, float] = (0.152, 0.113, 0.124)  # random walk [deg/sqrt(s)]
    # True: each flight's slow position error has RMS pos_slow_C_m and its ln(scale) walk RMS
    # log_scale_drift_sqrt_s * sqrt(T/2) over the VO's span T (the walk's expected RMS); only
    # their shapes are random. False: free draws (the RMSE then varies ~+-45 % between seeds).
    # (slow_error_frame "camera" only.)
    per_flight_rms: bool = True
    # "camera": the slow error is a process per camera axis that turns with the camera (session
    # 1-2's, the demo's default: it reproduces the paper's row per flight; a filter that models
    # it is overconfident in yaw, since the error's turning carries a heading it linearizes
    # badly). "map": it builds up in V, driven along the camera's axes of the moment, and stays
    # in the map when the camera turns, as a VO's drift does (pos_slow_map_C_m; typical_*).
    slow_error_frame: str = "camera"
    # "map": stationary level per camera axis: (0.44, 0.20, 1.00) x 1.19 so that a flight's RMS
    # matches "camera"'s (docs/design.md 12.1).
    pos_slow_map_C_m: tuple[float, float, float] = (0.52, 0.24, 1.19)  # [m]
    # "map", True: a typical flight. The slow error and the ln(scale) walk are drawn again (their
    # own stream) until the flight's RMS of each, the slow error per axis of W and the walk, is
    # within typical_tolerance of its expected value on this path (the closest of
    # typical_max_draws otherwise). The draws stay those of the Gaussian processes, so a filter
    # that models them can be consistent; rescaling a draw to its level ("camera") cannot.
    typical_flight: bool = True
    typical_tolerance: float = 0.15  # [-]
    typical_max_draws: int = 2000  # [-]


@dataclass(frozen=True)
class CameraSimConfig:
    """Pinhole intrinsics like EuRoC cam0 (752x480, fx ~ fy ~ 458), no distortion; the mount."""

    width: int = 752  # [px]
    height: int = 480  # [px]
    fx: float = 458.0  # [px]
    fy: float = 458.0  # [px]
    cx: float = 376.0  # [px]
    cy: float = 240.0  # [px]
    # Pose of C in B: 10 cm ahead of and 3 cm below the IMU, forward-looking, tilted 20 deg down.
    T_BC: tuple[tuple[float, ...], ...] = (
        (0.0, -_S, _C, 0.10),
        (-1.0, 0.0, 0.0, 0.0),
        (0.0, -_C, -_S, -0.03),
        (0.0, 0.0, 0.0, 1.0),
    )
    # Pose of R in B: 10 cm below the IMU, +z_R pointing down (180 deg about body x).
    T_BR: tuple[tuple[float, ...], ...] = (
        (1.0, 0.0, 0.0, 0.0),
        (0.0, -1.0, 0.0, 0.0),
        (0.0, 0.0, -1.0, -0.10),
        (0.0, 0.0, 0.0, 1.0),
    )


@dataclass(frozen=True)
class TrajectoryConfig:
    """A multirotor flight as smooth profiles of horizontal speed, yaw and climb rate.

    Each profile is a list of knots (t_s, value); between knots the value moves with a C3
    smoothstep, so velocity is C2 and position C3: acceleration, jerk and hence the angular rate
    are continuous. Horizontal velocity = speed * [cos yaw, sin yaw] (the course follows yaw).
    W is ENU with its origin at the body at alignment; ``imu_height_m`` puts the ground below.
    """

    duration_s: float = 140.0  # [s]
    imu_height_m: float = 0.4  # IMU above the ground when landed; range sensor then reads 0.3 m [m]
    static_s: float = 6.0  # static on the ground before the take-off [s]
    takeoff_end_s: float = 11.0  # end of the vertical climb [s]
    speed_knots: tuple[tuple[float, float], ...] = ((0.0, 0.0),)  # (t [s], horizontal speed [m/s])
    yaw_knots_deg: tuple[tuple[float, float], ...] = ((0.0, 30.0),)  # (t [s], yaw ENU [deg])
    climb_knots: tuple[tuple[float, float], ...] = ((0.0, 0.0),)  # (t [s], vertical speed [m/s])


@dataclass(frozen=True)
class SimConfig:
    """The whole simulator config."""

    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    imu: ImuSimConfig = field(default_factory=ImuSimConfig)
    mag: MagSimConfig = field(default_factory=MagSimConfig)
    range: RangeSimConfig = field(default_factory=RangeSimConfig)
    vo: VoSimConfig = field(default_factory=VoSimConfig)
    camera: CameraSimConfig = field(default_factory=CameraSimConfig)
    gravity_m_s2: float = 9.81  # [m/s^2], as the filter's default


def noise_free(config: SimConfig) -> SimConfig:
    """The same config with every random error off (biases, noise, dropouts, VO errors).

    Deterministic parts stay: rates, the VO latency and scale, the hard-iron offset.
    """
    rep = dataclasses.replace
    return rep(
        config,
        imu=rep(
            config.imu,
            accelerometer_noise_density=0.0,
            accelerometer_random_walk=0.0,
            gyroscope_noise_density=0.0,
            gyroscope_random_walk=0.0,
            acc_turn_on_bias_sigma_m_s2=0.0,
            gyro_turn_on_bias_sigma_rad_s=0.0,
        ),
        mag=rep(config.mag, noise_uT=0.0),
        range=rep(config.range, noise_m=0.0, dropout_probability=0.0, spurious_probability=0.0),
        vo=rep(
            config.vo,
            pos_white_C_m=(0.0, 0.0, 0.0),
            pos_drift_V_m_sqrt_s=0.0,
            pos_slow_C_m=(0.0, 0.0, 0.0),
            pos_track_white_m=0.0,
            log_scale_drift_sqrt_s=0.0,
            att_white_C_deg=(0.0, 0.0, 0.0),
            att_drift_C_deg_sqrt_s=(0.0, 0.0, 0.0),
        ),
    )
