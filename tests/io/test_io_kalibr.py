"""Kalibr camchain and IMU yaml: T_BC = inv(T_cam_imu), models, use in place of sensor.yaml."""

from __future__ import annotations

import numpy as np
import pytest

from io_helpers import make_dataset
from uavpose.errors import InputError
from uavpose.io.asl import read_asl, write_asl
from uavpose.io.kalibr import (read_kalibr, read_kalibr_camchain, read_kalibr_imu, write_kalibr_camchain,
                               write_kalibr_imu)

IMU_YAML = """\
#Accelerometers
accelerometer_noise_density: 2.0000e-3   #Noise density (continuous-time)
accelerometer_random_walk:   3.0000e-3   #Bias random walk
#Gyroscopes
gyroscope_noise_density:     1.6968e-04  #Noise density (continuous-time)
gyroscope_random_walk:       1.9393e-05  #Bias random walk
rostopic:                    /imu0      #the IMU ROS topic
update_rate:                 200.0      #Hz (for discretization of the values above)
"""

T_BS_EUROC = np.array([[0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
                       [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
                       [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
                       [0.0, 0.0, 0.0, 1.0]])



def _camchain_text(T_cam_imu: np.ndarray) -> str:
    """A camchain as Kalibr prints it, for the EuRoC cam0 (T_cam_imu = inv(T_BS))."""
    rows = "".join(f"  - [{', '.join(repr(float(v)) for v in r)}]\n" for r in T_cam_imu)
    return ("cam0:\n  T_cam_imu:\n" + rows + "  cam_overlaps: [1]\n  camera_model: pinhole\n"
            "  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n"
            "  distortion_model: radtan\n  intrinsics: [458.654, 457.296, 367.215, 248.375]\n"
            "  resolution: [752, 480]\n  rostopic: /cam0/image_raw\n  timeshift_cam_imu: 0.0015\n")


CAMCHAIN = _camchain_text(np.linalg.inv(T_BS_EUROC))

def test_camchain_gives_euroc_T_BS(tmp_path):
    (tmp_path / "camchain.yaml").write_text(CAMCHAIN)
    kc = read_kalibr_camchain(tmp_path / "camchain.yaml")
    np.testing.assert_allclose(kc.T_BC, T_BS_EUROC, atol=1e-9)
    assert kc.camera.distortion_model == "radtan" and kc.camera.fx == 458.654 and kc.camera.width == 752
    assert kc.timeshift_cam_imu_s == 0.0015


def test_imu_yaml_flat_and_block(tmp_path):
    (tmp_path / "imu.yaml").write_text(IMU_YAML)
    n = read_kalibr_imu(tmp_path / "imu.yaml")
    assert (n.accelerometer_noise_density, n.gyroscope_random_walk, n.rate_hz) == (2e-3, 1.9393e-5, 200.0)
    (tmp_path / "imu2.yaml").write_text("imu0:\n" + "".join("  " + ln + "\n" for ln in IMU_YAML.splitlines()))
    assert read_kalibr_imu(tmp_path / "imu2.yaml") == n


def test_write_read_round_trip(tmp_path):
    ds = make_dataset(0)
    write_kalibr_camchain(ds.calib.camera, ds.calib.T_BC, tmp_path / "c.yaml", timeshift_cam_imu_s=-0.002)
    write_kalibr_imu(ds.calib.imu_noise, tmp_path / "i.yaml")
    cal = read_kalibr(tmp_path / "c.yaml", tmp_path / "i.yaml")
    np.testing.assert_allclose(cal.T_BC, ds.calib.T_BC, atol=1e-15)
    assert cal.camera == ds.calib.camera and cal.imu_noise == ds.calib.imu_noise
    assert read_kalibr_camchain(tmp_path / "c.yaml").timeshift_cam_imu_s == -0.002


def test_in_place_of_sensor_yaml(tmp_path):
    ds = make_dataset(1)
    write_asl(ds, tmp_path / "r")
    (tmp_path / "camchain.yaml").write_text(CAMCHAIN)
    (tmp_path / "imu.yaml").write_text(IMU_YAML.replace("2.0000e-3", "4.0e-3"))
    b = read_asl(tmp_path / "r", camchain=tmp_path / "camchain.yaml", imu_yaml=tmp_path / "imu.yaml")
    np.testing.assert_allclose(b.calib.T_BC, T_BS_EUROC, atol=1e-9)
    assert b.calib.imu_noise.accelerometer_noise_density == 4e-3


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("cam0:", "camX:"), "no camera 'cam0'"),
    (lambda s: s.replace("radtan", "fov"), "distortion_model 'fov'"),
    (lambda s: s.replace("pinhole", "omni"), "camera_model 'omni'"),
    (lambda s: s.replace("  - [0.0, 0.0, 0.0, 1.0]\n", ""), "T_cam_imu: expected 16 numbers"),
    (lambda s: s.replace("  - [0.0148", "  - [1.5148"), "not a rigid transform"),
    (lambda s: s.replace(", 1.76187114e-05]", "]").replace("-0.28340811, ", ""), "needs 4 or 5 coefficients"),
])
def test_bad_camchain(tmp_path, edit, match):
    (tmp_path / "c.yaml").write_text(edit(CAMCHAIN))
    with pytest.raises(InputError, match=match):
        read_kalibr_camchain(tmp_path / "c.yaml")


def test_bad_imu_yaml(tmp_path):
    (tmp_path / "i.yaml").write_text(IMU_YAML.replace("gyroscope_noise_density", "gyro_noise"))
    with pytest.raises(InputError, match=r"i.yaml: missing field 'gyroscope_noise_density'"):
        read_kalibr_imu(tmp_path / "i.yaml")
    (tmp_path / "i.yaml").write_text(IMU_YAML.replace("2.0000e-3", "-1.0"))
    with pytest.raises(InputError, match="must be positive"):
        read_kalibr_imu(tmp_path / "i.yaml")
