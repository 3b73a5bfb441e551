"""report.write_report on a synthetic run directory: one self-contained file, embedded images."""

from __future__ import annotations

import base64
import io
import re

import numpy as np
import pytest
from eval_helpers import write_run_dir

from uavpose.errors import InputError
from uavpose.eval import plots
from uavpose.eval.report import build_context, write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def external_refs(html: str) -> list[str]:
    """src/href values that are not data: URIs or in-page anchors, and any url(...) in styles."""
    refs = re.findall(r"""(?:src|href)\s*=\s*["']([^"']*)["']""", html, flags=re.I)
    bad = [r for r in refs if not (r.startswith("data:") or r.startswith("#"))]
    bad += re.findall(r"url\(\s*['\"]?(?!data:)([^)'\"]+)", html)
    bad += re.findall(r"<link\b[^>]*>", html, flags=re.I)
    bad += re.findall(r"<script\b[^>]*\bsrc=", html, flags=re.I)
    return bad


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    run = write_run_dir(tmp_path_factory.mktemp("run"))
    out = write_report(run)
    return run, out, out.read_text()


class TestFullRun:
    def test_one_file_in_the_run_dir(self, report):
        run, out, _ = report
        assert out == run / "report.html"
        assert [p.name for p in run.iterdir() if p.name.startswith(".")] == []  # no temp files left

    def test_images_embedded_and_decodable(self, report):
        _, _, html = report
        images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
        assert len(images) >= 9
        for img in images:
            assert base64.b64decode(img)[:8] == PNG_MAGIC

    def test_no_external_references(self, report):
        _, _, html = report
        assert external_refs(html) == []
        assert "http://" not in html and "https://" not in html

    def test_every_section_present_and_available(self, report):
        _, _, html = report
        for sid in ("trajectory", "states", "errors", "scale", "time_offset", "innovations", "streams", "table2", "health",
                    "config"):
            assert f'<section id="{sid}">' in html
        assert "Not available" not in html
        assert "0.941" in html and "likely radians" in html  # the paper's numbers beside ours
        assert "gate_probability: 0.999" in html
        assert "imu_gap" in html and "fuse" in html

    @pytest.mark.slow
    def test_context_counts(self, tmp_path):
        ctx = build_context(write_run_dir(tmp_path / "r"))
        streams = next(s for s in ctx["sections"] if s["id"] == "streams")
        assert streams["tables"][0]["rows"][0] == ["visual_pose", 140, 10, 2]
        inn = next(s for s in ctx["sections"] if s["id"] == "innovations")
        assert {r[0] for r in inn["tables"][0]["rows"]} == {"range", "visual_pose"}


# Per figure of the full synthetic run, per axes: (title, x label, y label, legend entries), as the
# report drew them before its figures were made faster (constrained layout, scatter markers).
FIGURE_AXES = [
    [("top view", "x [m]", "y [m]", ["estimate", "truth", "start"]), ("3-D view", "x [m]", "y [m]", [])],
    *[[(title, "", f"{a} [{unit}]", legend), ("", "", f"{b} [{unit}]", []), ("", "t [s]", f"{c} [{unit}]", [])]
      for title, (a, b, c), unit, legend in (
          ("position p_WB", "xyz", "m", ["truth", "estimate", "±3σ"]),
          ("attitude (ZYX Euler)", ("roll", "pitch", "yaw"), "deg", ["truth", "estimate", "±3σ"]),
          ("velocity v_WB", "xyz", "m/s", ["estimate", "±3σ"]),
          ("accelerometer bias", "xyz", "m/s²", ["estimate", "±3σ"]),
          ("gyro bias", "xyz", "rad/s", ["estimate", "±3σ"]),
          ("error estimate − truth (m), no alignment", "xyz", "m", ["estimate", "±3σ"]),
          ("error estimate − truth (deg), no alignment", ("roll", "pitch", "yaw"), "deg", ["estimate", "±3σ"]))],
    [("scale convergence", "t [s]", "scale [m / VO unit]", ["λ̂", "±σ_λ"]),
     ("height-change pairs", "Δz VO [VO units]", "Δh range [m]", ["used", "rejected", "λ̂ = 18.61"]), ("", "", "pairs", [])],
    [("t_d: a VO pose stamped t shows the body at t + t_d", "", "t_d [ms]", ["estimate", "±3σ"]),
     ("", "t [s]", "σ(t_d) [ms]", [])],
    [("", "", "NIS range", ["accepted", "gated", "gate (dof 1)", "E[NIS] = 1"]),
     ("", "t [s]", "NIS visual_pose", ["accepted", "gated", "gate (dof 6)", "E[NIS] = 6"])],
    [("updates over time (green used, red gated)", "t [s]", "", []), ("per-stream totals", "", "", ["used", "gated", "late"])],
]


def axes_texts(fig) -> list[tuple]:
    legend = lambda ax: [t.get_text() for t in ax.get_legend().get_texts()] if ax.get_legend() else []  # noqa: E731
    return [(ax.get_title(), ax.get_xlabel(), ax.get_ylabel(), legend(ax)) for ax in fig.axes]


def test_the_time_offset_section_gives_the_last_estimate_and_sigma(report):
    run, _, html = report
    rows = (run / "time_offset.csv").read_text().split()[-1].split(",")
    section = html.split('<section id="time_offset">')[1].split("</section>")[0]
    assert f"final t_d = {1e3 * float(rows[1]):.2f} ± {1e3 * float(rows[2]):.2f} ms" in section
    assert "data:image/png;base64," in section


def test_the_twelve_figures_titles_labels_and_legends(tmp_path, monkeypatch):
    drawn = []
    to_png = plots.png_base64
    monkeypatch.setattr(plots, "png_base64", lambda fig, *a, **kw: drawn.append(axes_texts(fig)) or to_png(fig, *a, **kw))
    build_context(write_run_dir(tmp_path / "r"), workers=1)  # drawn here, where the patch records them
    assert drawn == FIGURE_AXES


@pytest.mark.slow
def test_figures_drawn_on_two_processes_are_the_serial_ones(tmp_path):
    run = write_run_dir(tmp_path / "r")
    images = lambda ctx: [img for sec in ctx["sections"] for img in sec["images"]]  # noqa: E731
    serial, parallel = images(build_context(run, workers=1)), images(build_context(run, workers=2))
    assert len(serial) == len(FIGURE_AXES) and parallel == serial


def test_every_embedded_png_decodes_to_a_non_blank_image(report):
    from matplotlib.image import imread

    _, _, html = report
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    assert len(images) == len(FIGURE_AXES)
    for img in images:
        pixels = imread(io.BytesIO(base64.b64decode(img)), format="png")
        assert pixels.shape[0] >= 240 and pixels.shape[1] == 880 and pixels.shape[2] in (3, 4)
        assert float(np.var(pixels[..., :3])) > 1e-3  # not one colour
    blank = io.BytesIO()
    plots.new_figure(2, 1).savefig(blank, format="png")
    assert float(np.var(imread(io.BytesIO(blank.getvalue()), format="png")[..., :3])) == 0.0  # the check sees a blank one


def test_missing_optional_files_say_not_available(tmp_path):
    run = write_run_dir(tmp_path / "bare", full=False)
    html = write_report(run).read_text()
    for sid in ("errors", "scale", "time_offset", "innovations", "streams", "table2", "health", "config"):
        section = html.split(f'<section id="{sid}">')[1].split("</section>")[0]
        assert "Not available" in section, sid
    assert 'data:image/png;base64,' in html.split('<section id="trajectory">')[1].split("</section>")[0]


def test_no_estimate_is_refused(tmp_path):
    with pytest.raises(InputError, match="trajectory.tum"):
        write_report(tmp_path)
