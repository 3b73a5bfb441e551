"""uavpose.config: the config checks its own enums and ranges, by name, however it is built."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from uavpose.config import Config, VisionConfig, dump_yaml, from_dict, load_yaml
from uavpose.errors import ConfigError


@pytest.mark.parametrize("field, value", [
    ("vo_error_model", "colored"),
    ("vo_slow_frame", "body"),
    ("vo_track_length_m", -1.0),
    ("vo_track_length_m", float("nan")),
    ("vo_track_order", 3),
])
def test_a_vision_setting_that_cannot_work_is_refused_by_name(field, value):
    with pytest.raises(ConfigError, match=f"vision.{field}"):
        VisionConfig(**{field: value})
    with pytest.raises(ConfigError, match=f"vision.{field}"):
        dataclasses.replace(Config().vision, **{field: value})


def test_a_bad_value_in_a_yaml_file_is_refused_before_any_work(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("vision:\n  vo_error_model: colored\n")
    with pytest.raises(ConfigError, match="vision.vo_error_model: expected 'white' or 'markov', got 'colored'"):
        load_yaml(Config, path)


def test_the_resolved_config_round_trips():
    cfg = from_dict(Config, {"vision": {"vo_error_model": "markov", "vo_track_length_m": 13.0}})
    assert cfg.vision.vo_error_model == "markov" and cfg.vision.vo_track_length_m == 13.0
    assert from_dict(Config, yaml.safe_load(dump_yaml(cfg))) == cfg


@pytest.mark.parametrize("section, field, value", [
    ("scale", "pair_dt_s", 0.0),  # made pairs of every frame with itself: hours and gigabytes
    ("scale", "end_frames", 0),
    ("scale", "gamma", 1.5),
    ("scale", "height_source", "sonar"),
    ("vision", "sigma_p_m", 0.0),  # a VO trusted to the nanometre: the filter diverges
    ("vision", "vo_white_p_C_m", [0.1, -0.1, 0.1]),
    ("filter", "gate_probability", 1.5),
    ("filter", "gate_probability", 1.0),
    ("align", "window_s", 0.0),
    ("align", "min_static_s", 0.5),  # shorter than the 1 s window
    ("align", "initial_ba_sigma_m_s2", float("nan")),
])
def test_a_value_that_cannot_work_is_refused_by_name(tmp_path, section, field, value):
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({section: {field: value}}))
    with pytest.raises(ConfigError, match=rf"{section}\.{field}: expected|{section}\.{field}: .* shorter"):
        load_yaml(Config, path)


def test_the_defaults_and_every_demo_config_pass_their_own_checks():
    from uavpose.app.demo import DemoConfig, frontend_demo_config, map_demo_config

    for cfg in (Config(), DemoConfig().estimator, map_demo_config().estimator, frontend_demo_config().estimator):
        assert from_dict(Config, yaml.safe_load(dump_yaml(cfg))) == cfg
