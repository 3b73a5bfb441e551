"""The report in a real browser (headless Chromium): every image loads and is not blank, no script
error, screenshot.

Skips when Chromium is absent (install: ``apt-get install -y chromium``). The page's own inline
script marks ``<body>`` with ``data-images-ok``, ``data-images-total`` and ``data-errors`` after
the load event; ``--dump-dom`` returns the DOM with those attributes. The screenshot goes to
``test-output/report.png`` in the repository root (git-ignored).
"""

from __future__ import annotations

import base64
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from eval_helpers import REPO, write_run_dir

from uavpose.eval.report import write_report

CHROMIUM = next((c for c in ("/usr/bin/chromium", shutil.which("chromium"), shutil.which("chromium-browser")) if c and Path(c).exists()), None)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (/usr/bin/chromium)")]
OUT_DIR = REPO / "test-output"


def chromium(tmp: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={tmp / 'chromium-profile'}",
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def page_marks(tmp: Path, html: Path) -> dict[str, int]:
    res = chromium(tmp, "--virtual-time-budget=10000", "--dump-dom", html.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    body = re.search(r"<body\b([^>]*data-report-ready[^>]*)>", res.stdout)
    assert body is not None, "the page's load marker never ran"
    return {k: int(v) for k, v in re.findall(r'data-([a-z-]+)="(\d+)"', body.group(1))}


@pytest.fixture(scope="module")
def report_html(tmp_path_factory) -> Path:
    return write_report(write_run_dir(tmp_path_factory.mktemp("browser-run")))


def test_every_image_loads_without_errors(report_html, tmp_path):
    marks = page_marks(tmp_path, report_html)
    assert marks["images-total"] >= 9
    assert marks["images-ok"] == marks["images-total"]
    assert marks["errors"] == 0


# Draws each image on a canvas once the page has loaded and counts those whose pixels vary (not a
# blank image) and whose natural size is not zero; added to a copy of the report for this test only.
PIXEL_PROBE = """<script>
window.addEventListener("load", function () {
  var nonblank = 0, sized = 0;
  Array.prototype.forEach.call(document.images, function (im) {
    if (im.naturalWidth > 0 && im.naturalHeight > 0) { sized += 1; } else { return; }
    var c = document.createElement("canvas");
    c.width = im.naturalWidth; c.height = im.naturalHeight;
    var g = c.getContext("2d");
    g.drawImage(im, 0, 0);
    var d = g.getImageData(0, 0, c.width, c.height).data, n = 0, s = 0, s2 = 0;
    for (var i = 0; i < d.length; i += 4) { var v = d[i] + d[i + 1] + d[i + 2]; n += 1; s += v; s2 += v * v; }
    if (s2 / n - (s / n) * (s / n) > 1.0) { nonblank += 1; }
  });
  document.body.setAttribute("data-images-sized", String(sized));
  document.body.setAttribute("data-images-nonblank", String(nonblank));
});
</script></body>"""


def blank_png() -> str:
    """A white 50 x 40 PNG (matplotlib's empty figure), base64."""
    import io

    from uavpose.eval.plots import new_figure

    buf = io.BytesIO()
    new_figure(50 / 80, 40 / 80).savefig(buf, format="png", dpi=80)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def test_every_figure_is_non_empty(report_html, tmp_path):
    page = tmp_path / "probed.html"
    page.write_text(report_html.read_text().replace("</body>", PIXEL_PROBE))
    marks = page_marks(tmp_path, page)
    assert marks["images-total"] == 12  # with the camera-IMU time offset's (docs/design.md 3.9)
    assert marks["images-sized"] == marks["images-total"]
    assert marks["images-nonblank"] == marks["images-total"]


def test_the_pixel_probe_sees_a_blank_image(report_html, tmp_path):
    html = re.sub(r'src="data:image/png;base64,[^"]*"', f'src="data:image/png;base64,{blank_png()}"',
                  report_html.read_text(), count=1)
    page = tmp_path / "blank.html"
    page.write_text(html.replace("</body>", PIXEL_PROBE))
    marks = page_marks(tmp_path, page)
    assert marks["images-sized"] == marks["images-total"] == 12
    assert marks["images-nonblank"] == marks["images-total"] - 1


def test_marker_detects_broken_images_and_script_errors(report_html, tmp_path):
    html = report_html.read_text()
    broken = html.replace("data:image/png;base64,i", "data:image/png;base64,XXXX", 1)
    broken = broken.replace("</body>", "<script>notDefinedAnywhere();</script></body>")
    page = tmp_path / "broken.html"
    page.write_text(broken)
    marks = page_marks(tmp_path, page)
    assert marks["images-ok"] == marks["images-total"] - 1
    assert marks["errors"] >= 2


def test_screenshot(report_html, tmp_path):
    OUT_DIR.mkdir(exist_ok=True)
    shot = OUT_DIR / "report.png"
    shot.unlink(missing_ok=True)
    res = chromium(tmp_path, f"--screenshot={shot}", "--window-size=1280,2000", report_html.as_uri())
    assert res.returncode == 0, res.stderr[-2000:]
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000
