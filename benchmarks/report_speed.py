"""Seconds to write a run folder's report.html: per figure, reading and tables, rendering, total.

Usage: python benchmarks/report_speed.py [RUN_DIR] [--repeat 3] [--cpu] [--workers N]
Without RUN_DIR the demo's run (seed 0, paper-outdoor) is made first in a temporary folder (not
timed). The report is written to a temporary file, so RUN_DIR is left as it was. Each figure is
timed from the call that builds it to its base64 PNG (``plots.png_base64``); "reading and tables"
is the rest of ``build_context``. The imports of the report module and of matplotlib (which the
figures import when the first is drawn) are timed once, in this process, before the runs. The
fastest of ``--repeat`` runs is printed; ``--repeat 1`` keeps a fresh process's first-draw costs
(fonts, a cold interpreter), a few percent of CPU over the warm figures here. ``--cpu`` times CPU
seconds of this process instead of wall seconds (on a shared machine). A script, not a test: it
asserts nothing. The per-figure times are of reports drawn on this process alone (``workers=1``);
then the totals of reports drawn on ``--workers`` processes (default: the report's own choice,
``figure_jobs.default_workers``), wall seconds (CPU seconds would miss the children's).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

CLOCK = time.perf_counter
T_START = time.perf_counter(), time.process_time()
from uavpose.eval import figure_jobs, plots, report  # noqa: E402

IMPORT_S = time.perf_counter() - T_START[0], time.process_time() - T_START[1]
FIGURE_FUNCTIONS = ("trajectory_figure", "series_figure", "scale_figure", "nis_figure", "streams_figure")


def timed_figures(log: list[tuple[str, float]]) -> None:
    """Wrap the figure functions of ``plots`` so each figure's seconds (time in the call that builds
    it plus time in its ``png_base64``, measured apart so figures built side by side do not overlap)
    land in ``log``."""
    built: dict[int, tuple[str, float]] = {}

    def wrap(name, fn):
        def build(*args, **kw):
            t0 = CLOCK()
            fig = fn(*args, **kw)
            title = kw.get("title") or (args[-1] if name == "series_figure" and isinstance(args[-1], str) else "")
            built[id(fig)] = (f"{name}({title})" if title else name, CLOCK() - t0)
            return fig
        return build

    to_png = plots.png_base64

    def png(fig, *args, **kw):
        t0 = CLOCK()
        out = to_png(fig, *args, **kw)
        label, build_s = built.pop(id(fig))
        log.append((label, build_s + CLOCK() - t0))
        return out

    for name in FIGURE_FUNCTIONS:
        setattr(plots, name, wrap(name, getattr(plots, name)))
    plots.png_base64 = png


def one_report(run_dir: Path, out: Path, workers: int = 1) -> dict:
    log: list[tuple[str, float]] = []
    timed_figures(log)
    t0 = CLOCK()
    ctx = report.build_context(run_dir, workers)
    t1 = CLOCK()
    html = report.render_report(ctx)
    out.write_text(html)
    t2 = CLOCK()
    figures_s = sum(s for _, s in log)
    return {"figures": log, "reading and tables": t1 - t0 - figures_s, "render + write": t2 - t1, "total": t2 - t0}


def demo_run(tmp: Path) -> Path:
    from uavpose.app.demo import DemoConfig, run_demo

    run_demo([0], tmp / "demo", DemoConfig())
    return tmp / "demo"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", nargs="?", help="a run folder (default: the demo's, seed 0, made first)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cpu", action="store_true", help="CPU seconds of this process instead of wall seconds")
    ap.add_argument("--workers", type=int, default=None, help="processes for the last totals (default: the report's)")
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.cpu else time.perf_counter
    t0 = CLOCK()
    import matplotlib.figure, matplotlib.backends.backend_agg, mpl_toolkits.mplot3d  # noqa: E401, F401
    mpl_import_s = CLOCK() - t0
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(args.run_dir) if args.run_dir else demo_run(Path(tmp))
        originals = {name: getattr(plots, name) for name in FIGURE_FUNCTIONS + ("png_base64",)}
        runs = []
        for _ in range(max(1, args.repeat)):
            runs.append(one_report(run_dir, Path(tmp) / "report.html"))
            for name, fn in originals.items():
                setattr(plots, name, fn)
        workers = figure_jobs.default_workers() if args.workers is None else args.workers
        parallel = []
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            report.write_report(run_dir, Path(tmp) / "report.html", workers)
            parallel.append(time.perf_counter() - t0)
    best = min(runs, key=lambda r: r["total"])
    print(f"report of {run_dir} (fastest of {len(runs)} runs, {'CPU' if args.cpu else 'wall'} seconds)")
    print(f"  import of uavpose.eval.report{'':<44s} {IMPORT_S[1 if args.cpu else 0]:7.3f} s (once)")
    print(f"  import of matplotlib (Figure, Agg, mplot3d){'':<30s} {mpl_import_s:7.3f} s (once)")
    for label, s in best["figures"]:
        print(f"  figure {label:<64s} {s:7.3f} s")
    print(f"  {len(best['figures'])} figures{'':<58s} {sum(s for _, s in best['figures']):7.3f} s")
    for key in ("reading and tables", "render + write", "total"):
        print(f"  {key:<71s} {best[key]:7.3f} s")
    print(f"  {f'total, figures on {workers} process(es) (wall)':<71s} {min(parallel):7.3f} s")


if __name__ == "__main__":
    main()
