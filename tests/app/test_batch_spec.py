"""The batch spec (uavpose.app.batch_spec): expansion into tasks, and every bad input refused in one
line naming the spec field, before any task starts (the CLI exits 1 and writes nothing)."""

from __future__ import annotations

from pathlib import Path

import pytest

from uavpose.app.batch_spec import load_spec, parse_seeds
from uavpose.app.batch_task import config_hash
from uavpose.cli import main
from uavpose.errors import ConfigError


def _spec(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "spec.yaml"
    p.write_text(text)
    return p


class TestExpansion:
    def test_seeds_times_variants_with_a_grid(self, tmp_path):
        spec = load_spec(_spec(tmp_path, "simulations:\n  - {scenario: short-flight, seeds: 3-5, slow_error: map}\n"
                                         "variants:\n  - {name: base}\n"
                                         "  - {name: g, grid: {vision.sigma_p_m: [0.3, 0.4], filter.gate_probability: [0.99]}}\n"))
        names = [t.name for t in spec.tasks]
        assert len(names) == 9 and len(set(names)) == 9
        assert "short-flight-map-s004__g-001" in names
        g1 = next(t for t in spec.tasks if t.name == "short-flight-map-s004__g-001")
        assert g1.demo["estimator"]["vision"]["sigma_p_m"] == 0.4
        assert g1.demo["estimator"]["filter"]["gate_probability"] == 0.99
        assert g1.demo["sim"]["vo"]["slow_error_frame"] == "map"  # the map model of --slow-error map
        base = next(t for t in spec.tasks if t.name == "short-flight-map-s004__base")
        assert config_hash(base) != config_hash(g1)

    def test_recording_globs_and_paths_from_the_spec_folder(self, tmp_path):
        for n in ("a", "b"):
            (tmp_path / "rec" / n / "mav0").mkdir(parents=True)
        (tmp_path / "base.yaml").write_text("vision: {sigma_p_m: 0.2}\n")
        spec = load_spec(_spec(tmp_path, "recordings:\n  - {input: rec/*, config: base.yaml, align_window: [0, 2]}\n"
                                         "variants:\n  - {name: w, overrides: {scale.gamma: 0.9}}\n"))
        assert [t.name for t in spec.tasks] == ["a__w", "b__w"]
        t = spec.tasks[0]
        assert t.options["input"] == str(tmp_path / "rec" / "a") and t.options["align_window"] == [0.0, 2.0]
        assert "sigma_p_m: 0.2" in t.config_yaml and "gamma: 0.9" in t.config_yaml

    def test_simulator_parameters_set_the_simulated_flight(self, tmp_path):
        spec = load_spec(_spec(tmp_path, "simulations:\n  - {scenario: short-flight, seeds: 0}\n"
                                         "variants:\n  - {name: n, overrides: {sim.vo.pos_white_C_m: [0.01, 0.01, 0.02]}}\n"))
        assert spec.tasks[0].demo["sim"]["vo"]["pos_white_C_m"] == [0.01, 0.01, 0.02]

    @pytest.mark.parametrize("value, seeds", [("0-2", [0, 1, 2]), (7, [7]), ([1, 4], [1, 4]), (" 2 - 3 ", [2, 3])])
    def test_seed_forms(self, value, seeds):
        assert parse_seeds(value, "s") == seeds


BAD = {
    "unknown top-level key": ("simulatons:\n  - {seeds: 0-1}\n", r"spec.yaml: unknown key\(s\) \['simulatons'\]"),
    "unknown key in an entry": ("simulations:\n  - {seeds: 0-1, sed: 3}\n", r"simulations\[0\]: unknown key\(s\) \['sed'\]"),
    "non-numeric seed range": ("simulations:\n  - {seeds: a-b}\n", r"simulations\[0\].seeds: expected a seed range"),
    "backwards seed range": ("simulations:\n  - {seeds: 5-2}\n", r"simulations\[0\].seeds: the range '5-2' ends"),
    "unknown scenario": ("simulations:\n  - {scenario: mars, seeds: 0}\n", r"simulations\[0\].scenario: expected one of"),
    "missing recording": ("recordings:\n  - {input: nowhere/flight.bag}\n", r"recordings\[0\].input: .*nowhere/flight.bag: no such"),
    "glob matching nothing": ("recordings:\n  - {input: 'nowhere/*.bag'}\n", r"recordings\[0\].input: .*no recording matches"),
    "missing vo file": ("recordings:\n  - {input: ., vo: no.tum}\n", r"recordings\[0\].vo: .*no.tum: no such"),
    "grid with an unknown parameter": ("simulations:\n  - {seeds: 0}\nvariants:\n  - {name: g, grid: {vision.sigma_q: [1]}}\n",
                                       r"variants\[0\].grid: unknown parameter 'vision.sigma_q'"),
    "grid of an unknown section": ("simulations:\n  - {seeds: 0}\nvariants:\n  - {grid: {visoin.sigma_p_m: [1]}}\n",
                                   r"variants\[0\].grid: unknown parameter 'visoin.sigma_p_m'"),
    "unknown simulator parameter": ("simulations:\n  - {seeds: 0}\nvariants:\n  - {overrides: {sim.vo.nope: 1}}\n",
                                    r"variants\[0\].overrides: unknown parameter 'sim.vo.nope' \(sim.vo has \["),
    "grid value not a list": ("simulations:\n  - {seeds: 0}\nvariants:\n  - {grid: {vision.sigma_p_m: 1}}\n",
                              r"variants\[0\].grid.vision.sigma_p_m: expected a non-empty list"),
    "override of a wrong type": ("simulations:\n  - {seeds: 0}\nvariants:\n  - {name: x, overrides: {vision.sigma_p_m: big}}\n",
                                 r"simulations\[0\] with variant x: config.vision.sigma_p_m: expected a number"),
    "no task": ("variants:\n  - {name: x}\n", r"spec.yaml: no task"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_spec_is_one_line_naming_the_field(tmp_path, case):
    text, pattern = BAD[case]
    with pytest.raises(ConfigError, match=pattern) as e:
        load_spec(_spec(tmp_path, text))
    assert "\n" not in str(e.value)


def test_cli_refuses_a_bad_spec_before_any_task(tmp_path, capsys):
    spec = _spec(tmp_path, "simulations:\n  - {seeds: 0-1}\nvariants:\n  - {grid: {vision.nope: [1]}}\n")
    assert main(["batch", str(spec), "--out", str(tmp_path / "out"), "--engine", "process"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "variants[0].grid: unknown parameter 'vision.nope'" in err[0]
    assert not (tmp_path / "out").exists()


def test_cli_refuses_an_out_that_is_no_batch_folder(tmp_path, capsys):
    spec = _spec(tmp_path, "simulations:\n  - {seeds: 0}\n")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "mine.txt").write_text("x")
    assert main(["batch", str(spec), "--out", str(tmp_path / "out"), "--engine", "process"]) == 1
    assert "no batch folder" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["mine.txt"]
