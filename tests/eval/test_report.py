"""report.write_report on a synthetic run directory: one self-contained file, embedded images."""

from __future__ import annotations

import base64
import re

import pytest
from eval_helpers import write_run_dir

from uavpose.errors import InputError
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
        for sid in ("trajectory", "states", "errors", "scale", "innovations", "streams", "table2", "health", "config"):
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


def test_missing_optional_files_say_not_available(tmp_path):
    run = write_run_dir(tmp_path / "bare", full=False)
    html = write_report(run).read_text()
    for sid in ("errors", "scale", "innovations", "streams", "table2", "health", "config"):
        section = html.split(f'<section id="{sid}">')[1].split("</section>")[0]
        assert "Not available" in section, sid
    assert 'data:image/png;base64,' in html.split('<section id="trajectory">')[1].split("</section>")[0]


def test_no_estimate_is_refused(tmp_path):
    with pytest.raises(InputError, match="trajectory.tum"):
        write_report(tmp_path)
