"""``batch_report.html`` of ``uavpose batch``: the distributions over seeds and variants of the
results table's rows (box plots of the Table 2 RMSE per axis against the paper's rows, the ATE and
the scale), the filter's consistency over all runs (NEES and NIS against their 95 % intervals),
timings, and a table of the failed tasks. One self-contained page: figures as PNG data URIs
(:func:`uavpose.eval.plots.png_base64`), and the load marker the headless-browser test reads.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_write_text
from .consistency import chi2_bounds
from .plots import new_figure, png_base64
from .table2 import PAPER_TABLE2, TABLE_AXES

_MARKER_SCRIPT = """<script>
(function () {
  var errors = 0;
  window.addEventListener("error", function () { errors += 1; }, true);
  window.addEventListener("load", function () {
    var im = Array.prototype.slice.call(document.images);
    var ok = im.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
    document.body.setAttribute("data-images-total", String(im.length));
    document.body.setAttribute("data-images-ok", String(ok));
    document.body.setAttribute("data-errors", String(errors));
    document.body.setAttribute("data-report-ready", "1");
  });
})();
</script>"""
_STYLE = ("body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1180px;color:#222}"
          "img{max-width:100%;display:block;margin:.6em 0}table{border-collapse:collapse;font-size:.9em}"
          "th,td{border:1px solid #ccc;padding:.2em .6em;text-align:left}.note{color:#555}")


def _values(flat: list[dict], col: str, group: str) -> np.ndarray:
    v = [r.get(col) for r in flat if r["status"] == "ok" and _group(r) == group]
    return np.array([x for x in v if x is not None], dtype=float)


def _group(r: dict) -> str:
    return f"{r['input']} {r['variant']}" + ("" if r.get("slow_error") in (None, "camera") else f" ({r['slow_error']})")


def _boxes(ax, data: list[np.ndarray], labels: list[str]) -> None:
    keep = [(d, lab) for d, lab in zip(data, labels) if d.size]
    if keep:
        ax.boxplot([d for d, _ in keep], tick_labels=[lab for _, lab in keep], showmeans=True)
        ax.tick_params(axis="x", labelrotation=20, labelsize=7)
    else:
        ax.text(0.5, 0.5, "no runs", ha="center", transform=ax.transAxes)


def table2_figure(flat: list[dict], groups: list[str], method: str, paper_row: str):
    """RMSE per axis (the paper's columns), one box per group, the paper's row as a dashed line."""
    fig = new_figure(12, 3.4)
    for i, axis in enumerate(TABLE_AXES):
        ax = fig.add_subplot(1, len(TABLE_AXES), i + 1)
        _boxes(ax, [_values(flat, f"{method}.{axis}.rmse", g) for g in groups], groups)
        paper = PAPER_TABLE2[paper_row].get(axis, {}).get("rmse")
        if paper is not None:
            ax.axhline(paper, color="tab:red", ls="--", lw=1, label=f"paper {paper_row}")
        ax.set(title=f"{axis} RMSE [{'m' if axis in 'xyz' else 'deg'}]")
        if i == 0:
            ax.legend(fontsize=7)
    fig.suptitle(f"{method}: Table 2 RMSE over the runs (box: quartiles, triangle: mean)")
    return fig


def ate_scale_figure(flat: list[dict], groups: list[str]):
    fig = new_figure(12, 3.4)
    ax = fig.add_subplot(1, 3, 1)
    _boxes(ax, [_values(flat, "ate_se3_rmse_m", g) for g in groups], groups)
    ax.set(title="fused ATE (SE(3)-aligned) [m]")
    ax = fig.add_subplot(1, 3, 2)
    ratio = []
    for g in groups:
        est, tru = _values(flat, "scale.estimate", g), _values(flat, "scale.truth", g)
        ratio.append(est / tru - 1.0 if est.size == tru.size and tru.size else np.array([]))
    _boxes(ax, ratio, groups)
    ax.set(title="scale error (estimate / truth - 1)")
    ax = fig.add_subplot(1, 3, 3)
    walls = [_values(flat, "wall_s", g) for g in groups]
    _boxes(ax, walls, groups)
    ax.set(title="wall time per task [s]")
    return fig


def consistency_figure(flat: list[dict], consistency: dict):
    """Per group: the runs' mean pose NEES (box, single-run 95 % interval of the mean is wider),
    the fraction of times the N-run average is inside its 95 % interval, pooled NIS / dof."""
    keys = sorted(consistency)
    fig = new_figure(12, 3.6)
    ax = fig.add_subplot(1, 3, 1)
    per_run = [np.array([r["pose_nees.mean"] for r in flat if r["status"] == "ok" and r.get("pose_nees.mean")
                         is not None and _consistency_key(r) == k], dtype=float) for k in keys]
    _boxes(ax, per_run, keys)
    ax.axhline(6.0, color="tab:green", lw=1, label="dof 6")
    ax.set(title="per-run mean pose NEES")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 3, 2)
    bars = [(f"{k[:18]} {name}", c["fraction_inside"]) for k in keys for name, c in
            (("pose", consistency[k].get("pose_nees")), ("state", consistency[k].get("state_nees"))) if c]
    bars += [(f"{k[:18]} NIS {kind}", row["over_runs"]["fraction_inside"]) for k in keys
             for kind, row in consistency[k]["nis"].items() if "over_runs" in row]
    ax.barh(range(len(bars)), [b[1] for b in bars], color="tab:blue")
    ax.set_yticks(range(len(bars)), [b[0] for b in bars], fontsize=7)
    ax.axvline(0.95, color="tab:red", ls="--", lw=1)
    ax.set(xlim=(0, 1), title="N-run check: fraction of times inside 95 %")
    ax = fig.add_subplot(1, 3, 3)
    pts = [(f"{k[:18]} {kind}", row) for k in keys for kind, row in consistency[k]["nis"].items()]
    for i, (_, row) in enumerate(pts):
        lo, hi = (b / row["dof"] for b in row["bounds"])
        ax.plot([lo, hi], [i, i], color="tab:gray", lw=3)
        ax.plot(row["mean_nis"] / row["dof"], i, "o", color="tab:green" if row["mean_inside"] else "tab:red")
    ax.set_yticks(range(len(pts)), [p[0] for p in pts], fontsize=7)
    ax.set(title="pooled accepted NIS / dof and its 95 % interval")
    return fig


def _consistency_key(r: dict) -> str:
    return f"{r['input']}-{r['slow_error']}__{r['variant']}"


def _table(head: list[str], rows: list[list]) -> str:
    cells = "".join(f"<th>{html.escape(str(h))}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{html.escape('' if c is None else str(c))}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table><tr>{cells}</tr>{body}</table>"


def consistency_rows(consistency: dict) -> list[list]:
    rows = []
    for k, c in sorted(consistency.items()):
        for name in ("pose_nees", "state_nees"):
            if name in c:
                lo, hi = chi2_bounds(c[name]["dof"], c["runs"])
                rows.append([k, name, c["runs"], f"{c[name]['mean']:.3f}", f"[{lo:.3f}, {hi:.3f}] (all runs)",
                             f"{c[name]['fraction_inside']:.3f}"])
        for kind, r in sorted(c["nis"].items()):
            inside = r["over_runs"]["fraction_inside"] if "over_runs" in r else None
            rows.append([k, f"NIS {kind} (pooled, {r['accepted']} accepted, {r['gated']} gated)", c["runs"],
                         f"{r['mean_nis']:.4f}", f"[{r['bounds'][0]:.4f}, {r['bounds'][1]:.4f}]",
                         None if inside is None else f"{inside:.3f}"])
    return rows


def write_batch_report(path: Path, flat: list[dict], consistency: dict, title: str = "uavpose batch") -> Path:
    """The page of a batch's flat rows (:func:`uavpose.app.batch_results.flat_row`) and its
    consistency groups (:func:`uavpose.app.batch_results.consistency_groups`)."""
    groups = sorted({_group(r) for r in flat if r["status"] == "ok"})
    figs = [("Fused estimate against the paper's fused row", table2_figure(flat, groups, "fused", "fused")),
            ("VO alone against the paper's ORB-SLAM row", table2_figure(flat, groups, "vo", "ORB-SLAM")),
            ("ATE, scale and timings", ate_scale_figure(flat, groups))]
    if consistency:
        figs.append(("Consistency over all runs (NEES, NIS)", consistency_figure(flat, consistency)))
    ok = sum(r["status"] == "ok" for r in flat)
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p>{len(flat)} tasks: {ok} ok, {len(flat) - ok} failed; "
             f"{sum(bool(r.get('resumed')) for r in flat)} complete from an earlier run.</p>"]
    for heading, fig in figs:
        parts.append(f"<h2>{html.escape(heading)}</h2><img alt='{html.escape(heading)}' "
                     f"src='data:image/png;base64,{png_base64(fig)}'>")
    if consistency:
        parts.append("<h2>Consistency table</h2><p class='note'>N-run check (Bar-Shalom): the runs' average at "
                     "each time against chi-square(dof N)/N; pooled NIS against a chi-square cut at the gate.</p>")
        parts.append(_table(["group", "quantity", "runs", "mean", "95 % interval", "fraction of times inside"],
                            consistency_rows(consistency)))
    failed = [[r["name"], r["input"], r["variant"], r.get("attempts"), r.get("error")] for r in flat if r["status"] != "ok"]
    parts.append(f"<h2>Failures ({len(failed)})</h2>" + (_table(["task", "input", "variant", "starts", "error"], failed)
                                                         if failed else "<p>none</p>"))
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style>{_MARKER_SCRIPT}</head><body>{''.join(parts)}</body></html>\n")
    atomic_write_text(path, page)
    return path


__all__ = ["ate_scale_figure", "consistency_figure", "consistency_rows", "table2_figure", "write_batch_report"]
