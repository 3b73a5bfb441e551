"""uavpose.config: the config checks its own enums and ranges, by name, however it is built."""

from __future__ import annotations

import dataclasses

import pytest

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
    import yaml

    assert from_dict(Config, yaml.safe_load(dump_yaml(cfg))) == cfg
