"""One focused test per bug the readers' fuzz suite found (test_fuzz_*.py); each failed before its fix."""

from __future__ import annotations

import json
import logging

import pytest

from fuzz_harness import mutate
from io_helpers import make_dataset
from uavpose.config import Config, load_yaml
from uavpose.errors import ConfigError, InputError
from uavpose.eval.run_files import stream_counts
from uavpose.io.rosbag import read_bag
from uavpose.io.rosbag_write import write_bag
from uavpose.io.trajectory import read_trajectory


def test_kitti_pose_far_away_is_an_error_naming_the_file(tmp_path):
    """Was: 'trajectory.p: |coordinate| above 1e+07 m at row 1' (no file named)."""
    rows = ["1 0 0 0 0 1 0 0 0 0 1 0", "1 0 0 1e38 0 1 0 0 0 0 1 0", "1 0 0 2 0 1 0 0 0 0 1 0"]
    (tmp_path / "00.txt").write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"00\.txt: trajectory\.p: \|coordinate\| above"):
        read_trajectory(tmp_path / "00.txt", fmt="kitti")


@pytest.mark.parametrize("value", ["nan", "inf", "-3", "2.5", "many"])
def test_streams_csv_count_that_is_not_a_whole_number(tmp_path, value):
    """Was: ValueError/OverflowError from int(nan), int(inf)."""
    (tmp_path / "streams.csv").write_text(f"stream,used,gated,late\nvo,{value},0,0\n")
    with pytest.raises(InputError, match=r"streams\.csv: row 2 used: .* is not a count"):
        stream_counts(tmp_path)


def test_summary_json_of_the_wrong_shape(tmp_path):
    """Was: AttributeError on a list at the top or a stream that is not a mapping."""
    (tmp_path / "summary.json").write_text(json.dumps([1, 2]))
    assert stream_counts(tmp_path) is None
    (tmp_path / "summary.json").write_text(json.dumps({"streams": {"vo": 3}}))
    with pytest.raises(InputError, match=r"summary\.json: streams\.vo is not a mapping"):
        stream_counts(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"streams": {"vo": {"used": None}}}))
    with pytest.raises(InputError, match=r"summary\.json: streams\.vo\.used: None is not a count"):
        stream_counts(tmp_path)


def test_config_section_check_names_the_file(tmp_path):
    """Was: 'vision.vo_slow_order: expected 1 or 2, got 0' (no file named)."""
    path = tmp_path / "c.yaml"
    path.write_text("vision:\n  vo_slow_order: 0\n")
    with pytest.raises(ConfigError, match=rf"^{path}: .*vo_slow_order"):
        load_yaml(Config, path)


def test_bag_with_broken_metadata_is_read_from_its_database_with_a_one_line_warning(tmp_path, caplog):
    """Was: rosbags' multi-line YAML error inside the message; the database itself is whole."""
    bag = write_bag(make_dataset(3, n_imu=40), tmp_path / "b", version=2, storage="sqlite3")
    (tmp_path / "b" / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n x: [\n")
    with caplog.at_level(logging.WARNING, logger="uavpose.io.rosbag"):
        ds = read_bag(bag)
    assert len(ds.imu) == 40 and ds.meta["file_corrupt"]
    reason = ds.meta["file_truncated"]["reason"]
    assert "YAML" in reason and "\n" not in reason
    assert any("truncated or corrupt bag" in r.getMessage() and reason in r.getMessage() for r in caplog.records)


def test_bag_failing_part_way_with_nothing_to_scan_is_an_error(tmp_path):
    """Was: 'ReaderError: Reader is not open.' -- a bag whose read fails part way, and whose scan
    finds nothing usable, was closed twice (fuzz case ('flip', 504) of the ROS 1 fixture)."""
    path = write_bag(make_dataset(seed=3, n_imu=80), tmp_path / "bag1.bag", version=1)
    path.write_bytes(mutate(path.read_bytes(), "flip", 504))
    with pytest.raises(InputError, match=r"bag1\.bag: not a readable ROS bag \(ReaderError: Got only"):
        read_bag(path)


def test_bag_imu_topic_with_no_decodable_message_is_an_error_naming_it(tmp_path):
    """Was: 'ValueError: cannot reshape array of size 0' when no message of a topic decoded."""
    path = write_bag(make_dataset(seed=3, n_imu=80), tmp_path / "bag1.bag", version=1)
    path.write_bytes(mutate(path.read_bytes(), "flip", 1190))
    with pytest.raises(InputError, match=r"bag1\.bag topic /imu0: (\d+) of \1 rows unusable"):
        read_bag(path)


def test_bag_other_topic_with_no_decodable_message_is_skipped_naming_it(tmp_path, caplog):
    """The same for the VO topic (fuzz case ('flips', 28337)): since issue 16 the topic is skipped
    with one warning naming it and the read goes on (docs/design.md 9)."""
    import logging

    path = write_bag(make_dataset(seed=3, n_imu=80), tmp_path / "bag1.bag", version=1)
    path.write_bytes(mutate(path.read_bytes(), "flips", 28337))
    with caplog.at_level(logging.WARNING):
        ds = read_bag(path)
    said = [r.getMessage() for r in caplog.records if "skipped, the run goes on" in r.getMessage()]
    assert len(said) == 1 and "topic /vo0/pose (vo) skipped" in said[0] and "rows unusable" in said[0]
    assert ds.vo is None and "/vo0/pose" in ds.meta["topics_skipped"] and len(ds.imu)
