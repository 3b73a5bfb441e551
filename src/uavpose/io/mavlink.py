"""MAVLink messages to and from the project's samples, with pymavlink (docs/design.md section 15).

Read (a flight controller's streams, every frame conversion in :mod:`uavpose.io.mavlink_frames`):

- ``HIGHRES_IMU``: ``time_usec``; specific force [m/s^2], rate [rad/s] (FRD) when
  ``fields_updated`` has their bits, the magnetic field [gauss] (FRD) when it has the mag bits;
- ``SCALED_IMU`` (``time_boot_ms``) and ``RAW_IMU`` (``time_usec``), used only while no
  ``HIGHRES_IMU`` has come: force [mG, g0 = 9.80665 m/s^2], rate [mrad/s], field [mgauss].
  ``RAW_IMU`` carries raw ADC counts by the message's definition; ArduPilot, the autopilot that
  sends it, fills it with the scaled units above, which is what is assumed;
- ``DISTANCE_SENSOR`` facing down (``MAV_SENSOR_ROTATION_PITCH_270``): ``current_distance`` [cm],
  ``UINT16_MAX`` unknown (NaN); other orientations are not the height sensor (ignored);
- ``ATTITUDE``: roll, pitch, yaw of FRD in NED, a reference that is never fused;
- ``ODOMETRY`` from a VO process (``--vo-in``): the camera pose in the VO's own frame as the VO
  gives it (``x y z`` = ``p_VC`` in VO units, ``q`` = ``q_VC`` w x y z; V and C are OpenCV camera
  frames, so nothing is converted), ``reset_counter`` = the map segment.

Write: ``ODOMETRY`` (frame ``MAV_FRAME_LOCAL_FRD``, child ``MAV_FRAME_BODY_FRD``, pose covariance
from the filter) and ``VISION_POSITION_ESTIMATE``; and, for the replayer, the streams above.
Time: ``t_s`` is the autopilot's clock in seconds (``time_usec`` * 1e-6, ``time_boot_ms`` * 1e-3).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..geometry import quat_to_rot, rot_to_quat, rots_to_rpy, rpy_to_rot
from .mavlink_frames import from_upper_triangle, pose_covariance_ned_frd, upper_triangle
from .px4_frames import attitude_ned_frd_enu_flu, body_frd_flu, world_ned_enu

G0_M_S2 = 9.80665  # MAVLink's milli-g
GAUSS_TO_UT = 100.0
UINT16_MAX = 65535
HIGHRES_ACC_GYRO = 0x3F  # fields_updated bits 0-5: xacc .. zgyro
HIGHRES_MAG = 0x1C0  # bits 6-8: xmag .. zmag
ROTATION_DOWN = 25  # MAV_SENSOR_ROTATION_PITCH_270
FRAME_LOCAL_FRD, FRAME_BODY_FRD = 20, 12
ESTIMATOR_VISION, ESTIMATOR_VIO = 3, 8
COMP_ID_VIO = 197  # MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
IMU_PRIORITY = {"HIGHRES_IMU": 3, "SCALED_IMU": 2, "RAW_IMU": 1}

_MAVUTIL: list[Any] = []


def mavutil():
    """pymavlink's ``mavutil`` speaking MAVLink 2 with the common messages (imported on first use:
    the dialect is chosen from the environment when the module loads)."""
    if not _MAVUTIL:
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil as mu

        mu.set_dialect("common")
        _MAVUTIL.append(mu)
    return _MAVUTIL[0]


def mavlink_module():
    """The MAVLink 2 message module (``MAVLink``, the ``MAV_*`` enums, the message classes)."""
    return mavutil().mavlink


@dataclass(frozen=True)
class Sample:
    """One decoded measurement on the autopilot's clock, in the project's frames.

    ``kind``: ``imu`` (``a`` = gyro [rad/s], ``b`` = specific force [m/s^2], FLU), ``mag`` (``a`` = field
    [uT], FLU), ``range`` (``a`` = range [m], NaN unknown), ``attitude`` (``a`` = ``q_WB``), ``vo``
    (``a`` = ``p_VC``, ``b`` = ``q_VC``, ``segment``)."""

    kind: str
    t_s: float
    a: np.ndarray
    b: np.ndarray | None = None
    segment: int = 0
    source: str = ""


def _imu_samples(t_s: float, acc_frd, gyro_frd, mag_frd, source: str, with_imu: bool, with_mag: bool) -> list[Sample]:
    out = []
    if with_imu:
        out.append(Sample("imu", t_s, body_frd_flu(gyro_frd), body_frd_flu(acc_frd), source=source))
    if with_mag:
        out.append(Sample("mag", t_s, body_frd_flu(mag_frd), source=source))
    return out


def decode(msg) -> list[Sample]:
    """The samples one message carries (none for a message that carries no measurement we use)."""
    kind = msg.get_type()
    if kind == "HIGHRES_IMU":
        f = int(msg.fields_updated)
        return _imu_samples(msg.time_usec * 1e-6, (msg.xacc, msg.yacc, msg.zacc), (msg.xgyro, msg.ygyro, msg.zgyro),
                            GAUSS_TO_UT * np.array([msg.xmag, msg.ymag, msg.zmag]), kind,
                            f & HIGHRES_ACC_GYRO == HIGHRES_ACC_GYRO, f & HIGHRES_MAG == HIGHRES_MAG)
    if kind in ("SCALED_IMU", "RAW_IMU"):
        t = msg.time_boot_ms * 1e-3 if kind == "SCALED_IMU" else msg.time_usec * 1e-6
        acc = 1e-3 * G0_M_S2 * np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float)
        gyro = 1e-3 * np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float)
        mag = 0.1 * np.array([msg.xmag, msg.ymag, msg.zmag], dtype=float)  # 1 mgauss = 0.1 uT
        return _imu_samples(t, acc, gyro, mag, kind, True, bool(np.any(mag != 0.0)))
    if kind == "DISTANCE_SENSOR":
        if msg.orientation != ROTATION_DOWN:
            return []
        r = math.nan if msg.current_distance == UINT16_MAX else 0.01 * msg.current_distance
        return [Sample("range", msg.time_boot_ms * 1e-3, np.array([r]), source=kind)]
    if kind == "ATTITUDE":
        R = rpy_to_rot(np.array([msg.roll, msg.pitch, msg.yaw]))
        return [Sample("attitude", msg.time_boot_ms * 1e-3, attitude_ned_frd_enu_flu(rot_to_quat(R)), source=kind)]
    if kind == "ODOMETRY":
        q = np.array(msg.q, dtype=float)
        return [Sample("vo", msg.time_usec * 1e-6, np.array([msg.x, msg.y, msg.z], dtype=float), q / np.linalg.norm(q)
                       if np.all(np.isfinite(q)) and np.linalg.norm(q) > 0 else q, int(msg.reset_counter), kind)]
    return []


# ------------------------------------------------------------------ what uavpose sends


@dataclass(frozen=True)
class PoseOut:
    """The filter's pose at ``t_s`` (autopilot clock) in W (ENU) / B (FLU), as ODOMETRY carries it."""

    t_s: float
    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    omega_B: np.ndarray  # bias-corrected body rate [rad/s]
    P_pose: np.ndarray  # 6x6 covariance of [dp (W), dtheta (B)]
    P_vel: np.ndarray  # 3x3 covariance of dv (W)
    reset_counter: int = 0


def odometry_message(mav, pose: PoseOut, time_usec: int):
    """``ODOMETRY`` of ``pose``: position and attitude of FRD in the local FRD (our W as NED),
    velocity and rates in the body FRD, covariances [m^2, rad^2] from the filter."""
    R_WB = quat_to_rot(pose.q_WB)
    p = world_ned_enu(pose.p_WB)
    q = attitude_ned_frd_enu_flu(pose.q_WB)
    v_B = body_frd_flu(R_WB.T @ pose.v_WB)
    w = body_frd_flu(pose.omega_B)
    T = R_WB.T * [[1.0], [-1.0], [-1.0]]  # W velocity error to body FRD
    vel_cov = np.full(21, np.nan)
    vel_cov[[0, 6, 11]] = np.diag(T @ pose.P_vel @ T.T)
    vel_cov[1:] = np.where(np.isnan(vel_cov[1:]), 0.0, vel_cov[1:])
    return mav.odometry_encode(int(time_usec), FRAME_LOCAL_FRD, FRAME_BODY_FRD, float(p[0]), float(p[1]), float(p[2]),
                               [float(x) for x in q], float(v_B[0]), float(v_B[1]), float(v_B[2]), float(w[0]), float(w[1]),
                               float(w[2]), [float(x) for x in upper_triangle(pose_covariance_ned_frd(pose.P_pose))],
                               [float(x) for x in vel_cov], pose.reset_counter & 0xFF, ESTIMATOR_VIO, 100)


def vision_position_message(mav, pose: PoseOut, time_usec: int):
    """``VISION_POSITION_ESTIMATE`` of ``pose`` (NED position, Euler angles of FRD in NED)."""
    p = world_ned_enu(pose.p_WB)
    rpy = rots_to_rpy(quat_to_rot(attitude_ned_frd_enu_flu(pose.q_WB))[None])[0]
    cov = upper_triangle(pose_covariance_ned_frd(pose.P_pose))
    return mav.vision_position_estimate_encode(int(time_usec), float(p[0]), float(p[1]), float(p[2]), float(rpy[0]),
                                               float(rpy[1]), float(rpy[2]), [float(x) for x in cov],
                                               pose.reset_counter & 0xFF)


def pose_from_odometry(msg) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """``(t_s, p_WB, q_WB, P_pose)`` of an ``ODOMETRY`` uavpose sent: back to W (ENU) / B (FLU)."""
    q_WB = attitude_ned_frd_enu_flu(np.array(msg.q, dtype=float))
    return (msg.time_usec * 1e-6, world_ned_enu(np.array([msg.x, msg.y, msg.z])), q_WB,
            pose_covariance_ned_frd(from_upper_triangle(msg.pose_covariance)))


# ------------------------------------------------------------------ what an autopilot sends (the replayer)


def highres_imu_message(mav, t_s: float, gyro_B=None, acc_B=None, field_B_uT=None):
    """``HIGHRES_IMU`` with the IMU (FLU, SI) and/or the magnetometer (FLU, uT); ``fields_updated`` says which."""
    acc = body_frd_flu(acc_B) if acc_B is not None else np.zeros(3)
    gyro = body_frd_flu(gyro_B) if gyro_B is not None else np.zeros(3)
    mag = body_frd_flu(field_B_uT) / GAUSS_TO_UT if field_B_uT is not None else np.zeros(3)
    fields = (HIGHRES_ACC_GYRO if acc_B is not None else 0) | (HIGHRES_MAG if field_B_uT is not None else 0)
    return mav.highres_imu_encode(usec(t_s), *(float(x) for x in acc), *(float(x) for x in gyro),
                                  *(float(x) for x in mag), 0.0, 0.0, 0.0, 0.0, fields)


def distance_sensor_message(mav, t_s: float, range_m: float, min_m: float, max_m: float):
    """``DISTANCE_SENSOR`` facing down, in whole centimetres as the message carries them."""
    cur = UINT16_MAX if not math.isfinite(range_m) else int(min(max(round(range_m * 100.0), 0), UINT16_MAX - 1))
    return mav.distance_sensor_encode(msec(t_s), int(round(min_m * 100)), int(round(max_m * 100)), cur, 1, 0,
                                      ROTATION_DOWN, 255)


def attitude_message(mav, t_s: float, q_WB: np.ndarray):
    rpy = rots_to_rpy(quat_to_rot(attitude_ned_frd_enu_flu(q_WB))[None])[0]
    return mav.attitude_encode(msec(t_s), float(rpy[0]), float(rpy[1]), float(rpy[2]), 0.0, 0.0, 0.0)


def vo_odometry_message(mav, t_s: float, p_VC: np.ndarray, q_VC: np.ndarray, segment: int):
    """A VO process's ``ODOMETRY``: ``p_VC``, ``q_VC`` as they are, ``reset_counter`` = segment."""
    nan21 = [math.nan] + [0.0] * 20
    return mav.odometry_encode(usec(t_s), FRAME_LOCAL_FRD, FRAME_BODY_FRD, *(float(x) for x in p_VC),
                               [float(x) for x in q_VC], math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                               nan21, nan21, int(segment) & 0xFF, ESTIMATOR_VISION, 100)


def usec(t_s: float) -> int:
    return int(round(t_s * 1e6))


def msec(t_s: float) -> int:
    return int(round(t_s * 1e3)) & 0xFFFFFFFF


__all__ = ["COMP_ID_VIO", "IMU_PRIORITY", "PoseOut", "Sample", "attitude_message", "decode",
           "distance_sensor_message", "highres_imu_message", "mavlink_module", "mavutil", "msec",
           "odometry_message", "pose_from_odometry", "usec", "vision_position_message", "vo_odometry_message"]
