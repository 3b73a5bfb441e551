"""Start-up: nothing heavy is imported before it is needed (each check in a fresh interpreter).

OpenCV only when the VO runs, matplotlib only when the report draws (``uavpose.eval.plots`` imports
it inside its drawing functions), and the report neither OpenCV, numba nor scipy.stats.
"""

from __future__ import annotations

import subprocess
import sys

from eval_helpers import write_run_dir

HEAVY = ("cv2", "matplotlib", "numba", "scipy.stats")


def loaded_after(code: str) -> list[str]:
    """Which of :data:`HEAVY` are in ``sys.modules`` after running ``code`` in a new interpreter."""
    probe = f"{code}\nimport sys\nprint('loaded:' + ','.join(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    last = out.strip().splitlines()[-1]
    assert last.startswith("loaded:"), out[-500:]
    return [m for m in last[len("loaded:"):].split(",") if m]


def test_cli_help_loads_nothing_heavy():
    code = "from uavpose.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass"
    assert loaded_after(code) == []


def test_importing_the_runners_and_the_report_loads_no_opencv_or_matplotlib():
    loaded = loaded_after("import uavpose.app.run, uavpose.app.demo, uavpose.eval.report, uavpose.eval.plots")
    assert "cv2" not in loaded and "matplotlib" not in loaded, loaded


def test_the_report_command_loads_matplotlib_only(tmp_path):
    run = write_run_dir(tmp_path / "run")
    code = f"from uavpose.cli import main\nassert main(['report', {str(run)!r}]) == 0"
    assert loaded_after(code) == ["matplotlib"]
    assert (run / "report.html").is_file()


def test_the_probe_sees_a_heavy_import():
    assert loaded_after("import cv2") == ["cv2"]
