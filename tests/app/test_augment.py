"""uavpose.app.augment: SIMULATED range and magnetometer from a recording's ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from uavpose.app.augment import augment, augmented_dataset, downward_T_BR
from uavpose.dataset import Calibration, Dataset, ImuStream, Truth
from uavpose.errors import InputError
from uavpose.geometry import quat_to_rot, rots_to_quats, rpy_to_rot
from uavpose.io import read_asl, write_asl
from uavpose.io.truth import interpolate_poses

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
V101 = DATA / "euroc_V1_01"
V101_GT = V101 / "groundtruth_alternatives" / "openvins_vicon2gt_V1_01_easy.csv"


def hover_dataset(n: int = 2000, t0_ns: int = 1_000_000_000_000) -> Dataset:
    """A slow synthetic climb (truth only matters here), body x up like EuRoC's IMU."""
    t = np.arange(n) / 200.0
    z = 1.0 + 0.5 * np.clip(t - 2.0, 0.0, None) / (t[-1] - 2.0)
    p = np.column_stack([0.1 * t, np.zeros(n), z])
    R0 = rpy_to_rot(np.array([0.0, -np.pi / 2 + 0.3, 0.2]))
    q = rots_to_quats(np.repeat(R0[None], n, axis=0))
    imu = ImuStream(t, np.zeros((n, 3)), np.tile(R0.T @ np.array([0.0, 0.0, 9.81]), (n, 1)))
    return Dataset(imu=imu, calib=Calibration(), truth=Truth(t, p, q), name="hover", t0_ns=t0_ns,
                   meta={"simulated": False, "simulated_streams": []})


def test_range_reads_height_over_flat_ground():
    ds = hover_dataset()
    aug, summary = augmented_dataset(ds, ds.truth, range_=True, mag=False, seed=3)
    info = summary["streams"]["range"]
    assert info["SIMULATED"] is True and summary["simulated_streams"] == ["range"]
    assert "range SIMULATED" in summary["SIMULATED"]
    r = aug.range.range_m
    assert len(r) == 200 and np.allclose(np.diff(aug.range.t_s), 0.05)  # 20 Hz on IMU stamps
    p, R = interpolate_poses(ds.truth, aug.range.t_s)
    beam_W = np.einsum("nij,j->ni", R, aug.calib.T_BR[:3, 2])
    np.testing.assert_allclose(beam_W[0], [0.0, 0.0, -1.0], atol=1e-12)  # points down at the first pose
    expected = (p[:, 2] - info["ground_z_m"]) / -beam_W[:, 2]
    ok = np.isfinite(r)
    assert ok.mean() > 0.9
    err = r[ok] - expected[ok]
    assert np.median(np.abs(err)) < 0.015  # 1 cm noise, plus rare spurious echoes
    assert np.array_equal(r[ok], r[ok].astype(np.float32).astype(np.float64))  # float32 values
    assert info["ground_z_m"] == pytest.approx(1.0 - 0.3)


def test_same_seed_same_bytes_and_mag_field():
    ds = hover_dataset()
    a, _ = augmented_dataset(ds, ds.truth, True, True, seed=5)
    b, _ = augmented_dataset(ds, ds.truth, True, True, seed=5)
    c, _ = augmented_dataset(ds, ds.truth, True, True, seed=6)
    np.testing.assert_array_equal(a.range.range_m, b.range.range_m)
    np.testing.assert_array_equal(a.mag.field_B, b.mag.field_B)
    assert not np.array_equal(a.mag.field_B, c.mag.field_B)
    R = quat_to_rot(ds.truth.q_WB[0])
    inc, dec = np.radians(45.0), np.radians(-3.0)
    m_W = 50.0 * np.array([np.cos(inc) * np.sin(dec), np.cos(inc) * np.cos(dec), -np.sin(inc)])
    np.testing.assert_allclose(a.mag.field_B.mean(axis=0), R.T @ m_W, atol=0.05)
    assert a.meta["simulated"] == ["mag", "range"]


def test_augment_writes_marked_folder(tmp_path):
    ds = hover_dataset()
    write_asl(ds, tmp_path / "rec")
    s = augment(tmp_path / "rec", tmp_path / "aug", range=True, mag=True, seed=1)
    back = read_asl(tmp_path / "aug")
    assert back.meta["simulated_streams"] == ["mag", "range"]
    for folder in ("range0", "mag0"):
        assert yaml.safe_load((tmp_path / "aug/mav0" / folder / "sensor.yaml").read_text())["simulated"] is True
    assert yaml.safe_load((tmp_path / "aug/mav0/imu0/sensor.yaml").read_text()).get("simulated") is not True
    saved = json.loads((tmp_path / "aug/augment.json").read_text())
    assert saved["SIMULATED"] == s["SIMULATED"] == "mag SIMULATED, range SIMULATED"
    np.testing.assert_array_equal(back.range.range_m, augmented_dataset(ds, ds.truth, True, True, 1)[0].range.range_m)
    np.testing.assert_allclose(back.calib.T_BR, downward_T_BR(ds.truth), atol=0)


def test_refusals(tmp_path):
    ds = hover_dataset()
    no_truth = Dataset(imu=ds.imu, calib=ds.calib, name="x", t0_ns=ds.t0_ns)
    write_asl(no_truth, tmp_path / "nogt")
    with pytest.raises(InputError, match="no ground truth"):
        augment(tmp_path / "nogt", tmp_path / "out")
    with pytest.raises(InputError, match="nothing to add"):
        augmented_dataset(ds, ds.truth, False, False)
    write_asl(ds, tmp_path / "rec")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "f").write_text("x")
    with pytest.raises(InputError, match="exists already"):
        augment(tmp_path / "rec", tmp_path / "busy")
    assert not (tmp_path / "out").exists()


@pytest.mark.skipif(not V101.is_dir(), reason=f"real data folder {V101} absent")
def test_euroc_v101_range_from_vicon2gt(tmp_path):
    s = augment(V101, tmp_path / "aug", range=True, gt=V101_GT, seed=0)
    ds = read_asl(tmp_path / "aug")
    assert ds.meta["simulated_streams"] == ["range"] and ds.truth is not None and ds.truth.b_a is not None
    assert len(ds.range) == s["streams"]["range"]["samples"] == 2895  # 20 Hz over the truth's 144.7 s
    still = ds.range.t_s < 5.0  # the MAV stands still for the first ~5 s (truth speed < 2 cm/s)
    r = ds.range.range_m[still & np.isfinite(ds.range.range_m)]
    assert abs(np.median(r) - 0.3 / np.cos(0.0) - (0.948 - 0.916)) < 0.02  # mount offset + start above the lowest point
