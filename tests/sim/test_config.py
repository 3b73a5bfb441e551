"""The simulator's config tree: round trip through the generic (de)serialisation, noise_free."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from uavpose.config import ImuConfig, dump_yaml, from_dict, to_dict
from uavpose.errors import ConfigError
from uavpose.sim.config import SimConfig, noise_free
from uavpose.sim.scenarios import default_config, simulate


def test_round_trip_through_yaml():
    cfg = default_config("paper-outdoor")
    back = from_dict(SimConfig, yaml.safe_load(dump_yaml(cfg)))
    assert back == cfg


def test_unknown_key_is_a_config_error():
    with pytest.raises(ConfigError, match="vo"):
        from_dict(SimConfig, {"vo": {"nope": 1.0}})


def test_imu_defaults_are_the_filters():
    imu, f = SimConfig().imu, ImuConfig()
    assert (imu.accelerometer_noise_density, imu.accelerometer_random_walk, imu.gyroscope_noise_density,
            imu.gyroscope_random_walk, imu.rate_hz) == (f.accelerometer_noise_density, f.accelerometer_random_walk,
                                                        f.gyroscope_noise_density, f.gyroscope_random_walk, f.rate_hz)


def test_noise_free_switches_every_random_error_off():
    clean = noise_free(SimConfig())
    numbers = to_dict(clean)
    assert numbers["imu"]["gyroscope_noise_density"] == 0.0 and numbers["range"]["dropout_probability"] == 0.0
    assert all(v == 0.0 for v in numbers["vo"]["att_white_C_deg"])
    assert clean.vo.latency_s == SimConfig().vo.latency_s  # deterministic parts stay
    a, b = simulate("short-flight", 1, noise_free=True), simulate("short-flight", 2, noise_free=True)
    for s in ("imu", "mag", "vo"):
        for f in dataclasses.fields(getattr(a, s)):
            x = getattr(getattr(a, s), f.name)
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, getattr(getattr(b, s), f.name))
    np.testing.assert_array_equal(a.range.range_m, b.range.range_m)


def test_bad_vo_start():
    cfg = default_config("short-flight")
    with pytest.raises(ConfigError, match="vo.start"):
        simulate("short-flight", 0, dataclasses.replace(cfg, vo=dataclasses.replace(cfg.vo, start="later")))
