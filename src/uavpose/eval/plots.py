"""Figures for the run report (matplotlib, Agg canvas; no pyplot, so no global figure state).

Every function builds and returns a new :class:`matplotlib.figure.Figure` from arrays it is given;
:func:`png_base64` renders one to a base64 PNG for embedding in HTML. matplotlib is imported inside
the functions, so importing this module (or the report) loads none of it.

Drawn for speed without changing what a figure shows: margins fixed in inches (no constrained-layout
passes), one artist per series, series longer than two points per pixel column thinned to each
column's extremes (:func:`uavpose.eval.decimate.minmax_indices`), one draw per figure.
"""

from __future__ import annotations

import base64
import functools
import io
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from .consistency import chi2_ppf
from .decimate import minmax_indices

if TYPE_CHECKING:
    from matplotlib.figure import Figure

EST_COLOR, GT_COLOR = "tab:blue", "tab:orange"
DPI = 80  # the PNGs' resolution: an 11-inch figure is 880 px wide, the report's column
WIDTH_IN = 11.0


def load_matplotlib() -> None:
    """Import what the figures use (matplotlib's Figure, Agg, mplot3d and ticker; PIL), which
    the first figure would otherwise import: before forking processes that draw."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.ticker  # noqa: F401
    import mpl_toolkits.mplot3d  # noqa: F401
    import PIL.PngImagePlugin  # noqa: F401


def new_figure(width_in: float, height_in: float) -> Figure:
    """A Figure on its own Agg canvas, with no layout engine (the callers place the axes)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def grid(fig: Figure, nrows: int, ncols: int, margins_in: tuple[float, float, float, float],
         gaps_in: tuple[float, float] = (0.0, 0.0), **kw: Any) -> np.ndarray:
    """``fig.subplots(nrows, ncols, squeeze=False, **kw)`` placed by margins (left, right, bottom,
    top) and gaps between axes (horizontal, vertical), all in inches."""
    w, h = fig.get_size_inches()
    left, right, bottom, top = margins_in
    ax_w = (w - left - right - (ncols - 1) * gaps_in[0]) / ncols
    ax_h = (h - bottom - top - (nrows - 1) * gaps_in[1]) / nrows
    spec = {"left": left / w, "right": 1 - right / w, "bottom": bottom / h, "top": 1 - top / h,
            "wspace": gaps_in[0] / ax_w, "hspace": gaps_in[1] / ax_h}
    return fig.subplots(nrows, ncols, squeeze=False, gridspec_kw=spec | kw.pop("gridspec_kw", {}), **kw)


def png_base64(fig: Figure) -> str:
    """The figure as a base64-encoded PNG (ASCII text) at its own dpi; the one draw of the figure.

    The pixels are ``savefig``'s; stored as RGB (the figure is opaque) with zlib level 1: about
    0.6 of the encoding time of savefig's RGBA at level 6 (12 against 20 ms for 880 x 496 px), for
    files a few percent larger."""
    from PIL import Image

    fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb)).save(buf, format="png", compress_level=1)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def columns(fig: Figure, ax: Any) -> int:
    """Pixel columns of ``ax`` in the PNG."""
    return max(1, int(ax.get_position().width * fig.get_size_inches()[0] * DPI))


def thin(x: np.ndarray, ys: list[np.ndarray], n_columns: int) -> np.ndarray:
    """Indices keeping every one of ``ys``' per-column extremes over ``x`` (their union)."""
    if len(x) <= 2 * n_columns:
        return np.arange(len(x))
    return np.unique(np.concatenate([minmax_indices(x, y, n_columns) for y in ys]))


def trajectory_figure(p_est: np.ndarray, p_gt: np.ndarray | None) -> Figure:
    """Top view (x-y) and 3-D view of the estimate and, when given, the truth [m]."""
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)

    fig = new_figure(WIDTH_IN, 5)
    top = fig.add_axes((0.07, 0.1, 0.42, 0.84))
    top.plot(p_est[:, 0], p_est[:, 1], color=EST_COLOR, lw=1, label="estimate")
    if p_gt is not None:
        top.plot(p_gt[:, 0], p_gt[:, 1], color=GT_COLOR, lw=1, label="truth")
    top.plot(p_est[0, 0], p_est[0, 1], "k^", label="start")
    top.set(xlabel="x [m]", ylabel="y [m]", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(loc="best")
    ax3 = fig.add_axes((0.53, 0.04, 0.44, 0.9), projection="3d")
    ax3.plot(p_est[:, 0], p_est[:, 1], p_est[:, 2], color=EST_COLOR, lw=1)
    if p_gt is not None:
        ax3.plot(p_gt[:, 0], p_gt[:, 1], p_gt[:, 2], color=GT_COLOR, lw=1)
    ax3.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="3-D view")
    return fig


def series_figure(
    t: np.ndarray,
    values: np.ndarray,
    names: tuple[str, ...],
    unit: str,
    sigma: np.ndarray | None = None,
    t_truth: np.ndarray | None = None,
    truth: np.ndarray | None = None,
    title: str = "",
) -> Figure:
    """One panel per column of ``values`` over ``t``, a ±3σ band when ``sigma`` is given."""
    k = values.shape[1]
    fig = new_figure(WIDTH_IN, 1.9 * k + 0.5)
    axes = grid(fig, k, 1, (0.85, 0.15, 0.5, 0.3), (0.0, 0.2), sharex=True)[:, 0]
    n_cols = columns(fig, axes[0])
    for i, ax in enumerate(axes):
        if truth is not None and t_truth is not None:
            j = thin(t_truth, [truth[:, i]], n_cols)
            ax.plot(t_truth[j], truth[j, i], color=GT_COLOR, lw=1, label="truth")
        j = thin(t, [values[:, i]], n_cols)
        ax.plot(t[j], values[j, i], color=EST_COLOR, lw=1, label="estimate")
        if sigma is not None:
            ok = np.flatnonzero(np.isfinite(sigma[:, i]))
            lo, hi = values[ok, i] - 3 * sigma[ok, i], values[ok, i] + 3 * sigma[ok, i]
            j = thin(t[ok], [lo, hi], n_cols)
            ax.fill_between(t[ok][j], lo[j], hi[j], color=EST_COLOR, alpha=0.2, lw=0, label="±3σ")
        ax.set_ylabel(f"{names[i]} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return fig


def scale_figure(scale: dict[str, np.ndarray] | None, pairs: dict[str, np.ndarray] | None) -> Figure:
    """Scale estimate with its standard error and pair count; the (z_vo, h_range) pairs."""
    fig = new_figure(WIDTH_IN, 4)
    left, right = grid(fig, 1, 2, (0.75, 0.15, 0.6, 0.3), (1.35, 0.0))[0]
    if scale is not None:
        t, lam, sig = scale["t"], scale["estimate"], scale["sigma"]
        left.plot(t, lam, color=EST_COLOR, label="λ̂")
        left.fill_between(t, lam - sig, lam + sig, color=EST_COLOR, alpha=0.25, lw=0, label="±σ_λ")
        left.set(xlabel="t [s]", ylabel="scale [m / VO unit]", title="scale convergence")
        twin = left.twinx()
        twin.step(t, scale["n_pairs"], color="gray", where="post", lw=0.8)
        twin.set_ylabel("pairs", color="gray")
        left.legend(loc="lower right")
    if pairs is not None:
        used = pairs["used"] > 0.5
        right.scatter(pairs["z_vo"][used], pairs["h_range"][used], s=14, c="tab:green", label="used")
        right.scatter(pairs["z_vo"][~used], pairs["h_range"][~used], s=14, c="tab:red", marker="x", label="rejected")
        if scale is not None and len(scale["estimate"]) and np.isfinite(scale["estimate"][-1]):
            z = np.linspace(np.min(pairs["z_vo"]), np.max(pairs["z_vo"]), 2)
            right.plot(z, scale["estimate"][-1] * z, "k--", lw=1, label=f"λ̂ = {scale['estimate'][-1]:.4g}")
        right.set(xlabel="Δz VO [VO units]", ylabel="Δh range [m]", title="height-change pairs")
        right.legend(loc="best")
    return fig


SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
WIDE_LOG_DECADES = 3.0  # a log axis spanning more decades has minor ticks at decades only


def plain_log_label(label: str) -> str:
    """A log axis label of matplotlib's mathtext form (``$\\mathdefault{2\\times10^{-3}}$``) as
    plain text with Unicode superscripts (``2×10⁻³``): drawn as text, not parsed as mathtext (the
    parse is cached per renderer, so redone for every figure: about 0.1 s of the NIS figure's 0.5)."""
    if not (label.startswith("$\\mathdefault{") and label.endswith("}$")):
        return label
    body = label[len("$\\mathdefault{"):-2].replace("\\times", "×")
    body = re.sub(r"\^\{([^}]*)\}", lambda m: m.group(1).translate(SUPERSCRIPT), body)
    return body.replace("-", "−")


@functools.cache
def plain_log_formatter_class() -> type:
    """matplotlib's ``LogFormatterSciNotation`` (the log axis' default), its labels in plain text."""
    from matplotlib.ticker import LogFormatterSciNotation

    class PlainLogFormatter(LogFormatterSciNotation):
        def __call__(self, x: float, pos: int | None = None) -> str:
            return plain_log_label(super().__call__(x, pos))

    return PlainLogFormatter


def set_log_y(ax: Any) -> None:
    """``ax.set_yscale("log")`` with the same ticks and labels, labels as plain text; on an axis of
    more than :data:`WIDE_LOG_DECADES` decades the minor ticks only at decades (no 2..9 between)."""
    from matplotlib.ticker import LogLocator

    ax.set_yscale("log")
    formatter = plain_log_formatter_class()
    ax.yaxis.set_major_formatter(formatter(10))
    ax.yaxis.set_minor_formatter(formatter(10, labelOnlyBase=False))
    lo, hi = ax.get_ylim()
    if np.log10(hi / lo) > WIDE_LOG_DECADES:
        ax.yaxis.set_minor_locator(LogLocator(10, subs=(1.0,)))


def nis_figure(innov: dict[str, np.ndarray], gate_probability: float) -> Figure:
    """NIS over time per measurement type (log scale) with the gate line χ²_dof(gate_probability)."""
    types = sorted(set(innov["type"].tolist()))
    fig = new_figure(WIDTH_IN, 1.9 * len(types) + 0.6)
    axes = grid(fig, len(types), 1, (0.85, 0.15, 0.5, 0.1), (0.0, 0.15), sharex=True)[:, 0]
    for ax, kind in zip(axes, types):
        m = innov["type"] == kind
        acc = innov["accepted"][m] > 0.5
        t, nis = innov["t"][m], np.maximum(innov["nis"][m], 1e-6)
        # markers as scatter(s=4 / s=8) drew them (size sqrt(s) pt, edge 1.5 pt), as one Line2D each
        ax.plot(t[acc], nis[acc], "o", ms=2.0, mew=1.5, color="tab:green", label="accepted")
        ax.plot(t[~acc], nis[~acc], "x", ms=8 ** 0.5, mew=1.5, color="tab:red", label="gated")
        for dof in sorted(set(innov["dof"][m].astype(int).tolist())):
            ax.axhline(chi2_ppf(gate_probability, dof), color="k", ls="--", lw=0.8, label=f"gate (dof {dof})")
            ax.axhline(dof, color="gray", ls=":", lw=0.8, label=f"E[NIS] = {dof}")
        set_log_y(ax)
        ax.set_ylabel(f"NIS {kind}")
        ax.legend(loc="upper right", fontsize="x-small", ncol=4)
    axes[-1].set_xlabel("t [s]")
    return fig


def streams_figure(innov: dict[str, np.ndarray] | None, counts: dict[str, dict[str, int]] | None) -> Figure:
    """Timeline of used/gated updates per stream, and the used/gated/late totals."""
    fig = new_figure(WIDTH_IN, 3.8)
    left, right = grid(fig, 1, 2, (1.35, 0.15, 0.75, 0.3), (0.45, 0.0), gridspec_kw={"width_ratios": [2, 1]})[0]
    if innov is not None:
        types = sorted(set(innov["type"].tolist()))
        for row, kind in enumerate(types):
            m = innov["type"] == kind
            acc = innov["accepted"][m] > 0.5
            left.plot(innov["t"][m][acc], np.full(acc.sum(), row), "|", color="tab:green", ms=10)
            left.plot(innov["t"][m][~acc], np.full((~acc).sum(), row + 0.25), "|", color="tab:red", ms=10)
        left.set_yticks(range(len(types)), types)
        left.set(xlabel="t [s]", title="updates over time (green used, red gated)")
    if counts:
        names = list(counts)
        x = np.arange(len(names))
        for j, (key, color) in enumerate((("used", "tab:green"), ("gated", "tab:red"), ("late", "tab:gray"))):
            right.bar(x + (j - 1) * 0.27, [counts[n][key] for n in names], 0.27, color=color, label=key)
        right.set_xticks(x, names, rotation=30)
        right.set(title="per-stream totals")
        right.legend(loc="best")
    return fig
