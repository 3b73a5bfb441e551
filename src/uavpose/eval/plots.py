"""Figures for the run report (matplotlib, Agg canvas; no pyplot, so no global figure state).

Every function builds and returns a new :class:`matplotlib.figure.Figure` from arrays it is given;
:func:`png_base64` renders one to a base64 PNG for embedding in HTML.
"""

from __future__ import annotations

import base64
import io

import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy.stats import chi2

EST_COLOR, GT_COLOR = "tab:blue", "tab:orange"


def new_figure(width_in: float, height_in: float) -> Figure:
    """A Figure on its own Agg canvas."""
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png_base64(fig: Figure, dpi: int = 80) -> str:
    """The figure as a base64-encoded PNG (ASCII text)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def trajectory_figure(p_est: np.ndarray, p_gt: np.ndarray | None) -> Figure:
    """Top view (x-y) and 3-D view of the estimate and, when given, the truth [m]."""
    fig = new_figure(11, 5)
    top = fig.add_subplot(1, 2, 1)
    top.plot(p_est[:, 0], p_est[:, 1], color=EST_COLOR, lw=1, label="estimate")
    if p_gt is not None:
        top.plot(p_gt[:, 0], p_gt[:, 1], color=GT_COLOR, lw=1, label="truth")
    top.plot(p_est[0, 0], p_est[0, 1], "k^", label="start")
    top.set(xlabel="x [m]", ylabel="y [m]", title="top view")
    top.set_aspect("equal", adjustable="datalim")
    top.legend(loc="best")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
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
    fig = new_figure(11, 1.9 * k + 0.5)
    axes = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    for i, ax in enumerate(axes):
        if truth is not None and t_truth is not None:
            ax.plot(t_truth, truth[:, i], color=GT_COLOR, lw=1, label="truth")
        ax.plot(t, values[:, i], color=EST_COLOR, lw=1, label="estimate")
        if sigma is not None:
            ok = np.isfinite(sigma[:, i])
            ax.fill_between(t[ok], values[ok, i] - 3 * sigma[ok, i], values[ok, i] + 3 * sigma[ok, i],
                            color=EST_COLOR, alpha=0.2, lw=0, label="±3σ")
        ax.set_ylabel(f"{names[i]} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return fig


def scale_figure(scale: dict[str, np.ndarray] | None, pairs: dict[str, np.ndarray] | None) -> Figure:
    """Scale estimate with its standard error and pair count; the (z_vo, h_range) pairs."""
    fig = new_figure(11, 4)
    left, right = fig.subplots(1, 2)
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


def nis_figure(innov: dict[str, np.ndarray], gate_probability: float) -> Figure:
    """NIS over time per measurement type (log scale) with the gate line χ²_dof(gate_probability)."""
    types = sorted(set(innov["type"].tolist()))
    fig = new_figure(11, 1.9 * len(types) + 0.6)
    axes = fig.subplots(len(types), 1, sharex=True, squeeze=False)[:, 0]
    for ax, kind in zip(axes, types):
        m = innov["type"] == kind
        acc = innov["accepted"][m] > 0.5
        t, nis = innov["t"][m], np.maximum(innov["nis"][m], 1e-6)
        ax.scatter(t[acc], nis[acc], s=4, c="tab:green", label="accepted")
        ax.scatter(t[~acc], nis[~acc], s=8, c="tab:red", marker="x", label="gated")
        for dof in sorted(set(innov["dof"][m].astype(int).tolist())):
            ax.axhline(chi2.ppf(gate_probability, dof), color="k", ls="--", lw=0.8, label=f"gate (dof {dof})")
            ax.axhline(dof, color="gray", ls=":", lw=0.8, label=f"E[NIS] = {dof}")
        ax.set_yscale("log")
        ax.set_ylabel(f"NIS {kind}")
        ax.legend(loc="upper right", fontsize="x-small", ncol=4)
    axes[-1].set_xlabel("t [s]")
    return fig


def streams_figure(innov: dict[str, np.ndarray] | None, counts: dict[str, dict[str, int]] | None) -> Figure:
    """Timeline of used/gated updates per stream, and the used/gated/late totals."""
    fig = new_figure(11, 3.8)
    left, right = fig.subplots(1, 2, width_ratios=[2, 1])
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
