"""Figures of the study and of a calibration report (matplotlib, headless).

Figures are built on ``matplotlib.figure.Figure`` with the Agg canvas, never through pyplot, so
nothing global is touched, no display is needed and figures are freed when dropped. Every
function takes plain arrays (mm, degrees) and returns a ``Figure``; ``save_png`` /
``png_bytes`` / ``png_data_uri`` turn one into a file, bytes or an inline ``data:`` URI.
"""

from __future__ import annotations

import base64
import io
import os
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: Default resolution of saved figures (dots per inch): small files, readable on screen.
DPI = 90
_RANDOM = "#4c72b0"
_SELECTED = "#c44e52"
_LOW = "#dd8452"
_HIGH = "#55a868"
#: Outliers, in every figure that shows them (used for nothing else, so a page can find them).
OUTLIER_COLOR = "#e3001b"
#: Most bins of a residual histogram.
MAX_BINS = 30


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Figure, dpi: int = DPI) -> bytes:
    """The figure as PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def png_data_uri(fig: Figure, dpi: int = DPI) -> str:
    """The figure as a ``data:image/png;base64,...`` URI (for a page that needs no network)."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(fig, dpi)).decode("ascii")


def save_png(fig: Figure, path: str | os.PathLike[str], dpi: int = DPI) -> None:
    """Write the figure to ``path`` as PNG."""
    with open(path, "wb") as fh:
        fh.write(png_bytes(fig, dpi))


def _fmt_rho(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def figure_o1_vs_rms(
    sizes: Sequence[int],
    o1: Sequence[np.ndarray],
    rms_mm: Sequence[np.ndarray],
    predicted_rms_mm: Sequence[np.ndarray],
    selected_o1: Sequence[float],
    selected_rms_mm: Sequence[float],
    selected_predicted_rms_mm: Sequence[float],
    spearman: Sequence[tuple[float | None, float | None]] | None = None,
    title: str | None = None,
) -> Figure:
    """O1 against actual (top row) and predicted (bottom row) RMS, one column per M.

    The seed's Figs. 3–5, with the product's selection for each M marked as a star.

    Parameters
    ----------
    sizes : the K subset sizes M.
    o1, rms_mm, predicted_rms_mm : K arrays, one value per random subset (RMS in mm).
    selected_o1, selected_rms_mm, selected_predicted_rms_mm : K values for the selected sets.
    spearman : K pairs (ρ(O1, RMS), ρ(O1, predicted)) shown in the panel titles.
    """
    k = len(sizes)
    fig = _figure(3.6 * k, 6.2)
    axes = fig.subplots(2, k, squeeze=False, sharex="col")
    for j, size in enumerate(sizes):
        x = np.asarray(o1[j], dtype=float)
        ok = np.isfinite(x) & (x > 0)
        for row, (ys, sel, label) in enumerate(
            (
                (rms_mm[j], selected_rms_mm[j], "actual RMS (mm)"),
                (predicted_rms_mm[j], selected_predicted_rms_mm[j], "predicted RMS (mm)"),
            )
        ):
            ax = axes[row, j]
            y = np.asarray(ys, dtype=float)
            good = ok & np.isfinite(y)
            ax.scatter(x[good], y[good], s=6, alpha=0.45, color=_RANDOM, lw=0, label="random")
            ax.scatter(
                [selected_o1[j]],
                [sel],
                marker="*",
                s=180,
                color=_SELECTED,
                edgecolor="black",
                lw=0.6,
                zorder=5,
                label="selected (D-optimal)",
            )
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(label)
            if row == 1:
                ax.set_xlabel("O1")
            rho = None if spearman is None else spearman[j][row]
            kind = "actual" if row == 0 else "predicted"
            ax.set_title(f"M = {size}: ρ(O1, {kind}) = {_fmt_rho(rho)}", fontsize=9)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def figure_residual_histograms(
    sizes: Sequence[int],
    low_errors_mm: Sequence[np.ndarray],
    high_errors_mm: Sequence[np.ndarray],
    low_o1: Sequence[float],
    high_o1: Sequence[float],
    selected_errors_mm: Sequence[np.ndarray] | None = None,
    selected_o1: Sequence[float] | None = None,
    ylabel: str = "poses",
) -> Figure:
    """Per-pose position errors after calibration: lowest- vs highest-O1 subset, per M.

    The seed's Figs. 6–7. Each array holds the errors at the evaluation poses (mm), e.g. one
    per pose and measurement campaign.
    """
    k = len(sizes)
    fig = _figure(3.6 * k, 3.2)
    axes = fig.subplots(1, k, squeeze=False)[0]
    for j, size in enumerate(sizes):
        ax = axes[j]
        series = [
            (low_errors_mm[j], _LOW, f"lowest O1 = {low_o1[j]:.3g}"),
            (high_errors_mm[j], _HIGH, f"highest O1 = {high_o1[j]:.3g}"),
        ]
        if selected_errors_mm is not None and selected_o1 is not None:
            series.append((selected_errors_mm[j], _SELECTED, f"selected O1 = {selected_o1[j]:.3g}"))
        top = max(float(np.max(s[0])) for s in series)
        bins = np.linspace(0.0, top * 1.02 if top > 0 else 1.0, 25)
        for values, color, label in series:
            v = np.asarray(values, dtype=float)
            rms = float(np.sqrt(np.mean(v**2)))
            ax.hist(v, bins=bins, histtype="step", lw=1.6, color=color, label=f"{label}")
            ax.axvline(rms, color=color, ls="--", lw=1.0)
        ax.set_title(f"M = {size} (dashed: RMS)", fontsize=9)
        ax.set_xlabel("|TCP error| after calibration (mm)")
        if j == 0:
            ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    return fig


def residual_bins(values_mm: np.ndarray) -> np.ndarray:
    """Histogram bin edges that fit the values: numpy's ``"auto"`` rule (the larger of the
    Sturges and Freedman–Diaconis counts) over their range, at most :data:`MAX_BINS` bins."""
    v = np.asarray(values_mm, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return np.array([0.0, 1.0])
    if v.max() == v.min():  # one value: one bin around it
        half = max(abs(float(v[0])) * 0.1, 1e-6)
        return np.array([v[0] - half, v[0] + half])
    edges = np.histogram_bin_edges(v, bins="auto")
    if len(edges) - 1 > MAX_BINS:
        edges = np.linspace(v.min(), v.max(), MAX_BINS + 1)
    return edges


def figure_calibration_residuals(
    before_mm: np.ndarray,
    after_mm: np.ndarray,
    outliers: np.ndarray | None = None,
    labels: Sequence[str] | None = None,
) -> Figure:
    """Residual per measurement before and after calibration (left), and the inliers' residuals
    after as a histogram (right); outliers drawn as crosses in :data:`OUTLIER_COLOR`, named.

    Parameters
    ----------
    before_mm, after_mm : arrays (N,), one residual magnitude per measurement, mm.
    outliers : array (N,) of bool, the measurements the robust loss flagged (default none).
    labels : N names shown next to the outliers (ids, file lines; default the index).
    """
    before = np.asarray(before_mm, dtype=float)
    after = np.asarray(after_mm, dtype=float)
    n = len(after)
    out = np.zeros(n, dtype=bool) if outliers is None else np.asarray(outliers, dtype=bool)
    names = [str(i) for i in range(n)] if labels is None else list(labels)
    fig = _figure(9.5, 3.4)
    ax, ax2 = fig.subplots(1, 2, width_ratios=[2, 1])
    idx = np.arange(len(before))
    ax.plot(idx, before, "o", ms=3, color=_LOW, label="before")
    ax.plot(idx[~out], after[~out], "o", ms=3, color=_HIGH, label="after")
    if out.any():
        ax.plot(idx[out], after[out], "X", ms=9, color=OUTLIER_COLOR, label="outlier (after)")
        for i in np.flatnonzero(out):
            ax.annotate(
                names[i], (idx[i], after[i]), xytext=(4, 4), textcoords="offset points",
                fontsize=7, color=OUTLIER_COLOR,
            )  # fmt: skip
    positive = np.concatenate([before[before > 0], after[after > 0]])
    if positive.size and positive.max() / max(positive.min(), 1e-12) > 50:
        ax.set_yscale("log")
    ax.set_xlabel("measurement")
    ax.set_ylabel("|residual| (mm)")
    ax.set_title("residual per measurement", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    inliers = after[~out & np.isfinite(after)]
    ax2.hist(inliers, bins=residual_bins(inliers), color=_HIGH, alpha=0.8)
    ax2.set_xlabel("|residual| after, inliers (mm)")
    ax2.set_ylabel("measurements")
    title = "after calibration"
    if out.any():
        title += f" ({int(out.sum())} outlier(s) left out)"
    ax2.set_title(title, fontsize=9)
    ax2.grid(alpha=0.3)
    return fig


def figure_parameter_errors(
    names: Sequence[str], delta: np.ndarray, std: np.ndarray, angular: np.ndarray
) -> Figure:
    """Estimated parameter errors (estimate − nominal) with ±2σ bars; lengths and angles apart.

    Parameters
    ----------
    names : the L parameter names.
    delta : array (L,), estimate − nominal (mm or degrees).
    std : array (L,), standard errors in the same units (NaN when unknown).
    angular : array (L,) of bool, True for angles (degrees).
    """
    names = list(names)
    delta = np.asarray(delta, dtype=float)
    std = np.asarray(std, dtype=float)
    angular = np.asarray(angular, dtype=bool)
    groups = [(~angular, "length error (mm)"), (angular, "angle error (deg)")]
    groups = [(m, lab) for m, lab in groups if m.any()]
    height = max(2.5, 0.22 * max(int(m.sum()) for m, _ in groups) + 1.0) if groups else 2.5
    fig = _figure(4.6 * max(len(groups), 1), height)
    axes = fig.subplots(1, max(len(groups), 1), squeeze=False)[0]
    for ax, (mask, label) in zip(axes, groups, strict=False):
        sel = np.flatnonzero(mask)
        y = np.arange(len(sel))
        err = np.where(np.isfinite(std[sel]), 2.0 * std[sel], 0.0)
        ax.barh(y, delta[sel], xerr=err, color=_RANDOM, alpha=0.8, ecolor="black", capsize=2)
        ax.set_yticks(y, [names[i] for i in sel], fontsize=7)
        ax.invert_yaxis()
        ax.axvline(0.0, color="black", lw=0.8)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle("estimate − nominal, ±2σ", fontsize=9)
    return fig


def figure_correlation(names: Sequence[str], correlation: np.ndarray) -> Figure:
    """The correlation matrix of the estimates as a heat map (−1 … 1).

    Parameters
    ----------
    names : the L parameter names.
    correlation : array (L, L), NaN where undefined.
    """
    c = np.asarray(correlation, dtype=float)
    n = len(names)
    side = min(9.0, max(3.5, 0.2 * n + 2.0))
    fig = _figure(side + 0.8, side)
    ax = fig.subplots()
    image = ax.imshow(np.ma.masked_invalid(c), cmap="RdBu_r", vmin=-1.0, vmax=1.0)
    ax.set_xticks(np.arange(n), list(names), rotation=90, fontsize=6)
    ax.set_yticks(np.arange(n), list(names), fontsize=6)
    ax.set_title("correlation of the estimates", fontsize=9)
    fig.colorbar(image, ax=ax, shrink=0.8)
    return fig


def figure_accuracy_map(
    tcp_mm: np.ndarray, std_before_mm: Sequence[float | None], std_after_mm: Sequence[float | None]
) -> Figure:
    """The accuracy map of a selection: the work poses' TCPs (top view, x–y in mm) coloured by
    the predicted TCP standard deviation (mm) before (measured poses only) and after adding the
    selected poses, on one colour scale.

    Parameters
    ----------
    tcp_mm : array (P, 3), the work poses' nominal TCP positions.
    std_before_mm, std_after_mm : (P,) predicted σ, mm; None/NaN where undefined (the prior
        alone does not identify the model).
    """
    tcp = np.asarray(tcp_mm, dtype=float).reshape(-1, 3)
    panels = [
        ("before (measured poses only)", np.array(std_before_mm, dtype=float)),
        ("after (+ the selected poses)", np.array(std_after_mm, dtype=float)),
    ]
    finite = np.concatenate([v[np.isfinite(v)] for _, v in panels])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    fig = _figure(8.0, 3.6)
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    image = None
    for ax, (title, std) in zip(axes, panels, strict=True):
        ok = np.isfinite(std)
        if ok.any():
            image = ax.scatter(
                tcp[ok, 0], tcp[ok, 1], c=std[ok], s=14, cmap="viridis", vmin=vmin, vmax=vmax
            )
        if not ok.all():
            ax.scatter(tcp[~ok, 0], tcp[~ok, 1], s=10, c="#bbbbbb", marker="x")
            if not ok.any():
                ax.text(0.5, 0.5, "not identified", transform=ax.transAxes, ha="center")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x, mm")
        ax.set_aspect("equal", adjustable="box")
    axes[0].set_ylabel("y, mm")
    if image is not None:
        fig.colorbar(image, ax=list(axes), shrink=0.85, label="predicted TCP σ, mm")
    return fig


#: Colours of rejected poses by reason in the cell preview (core.feasibility.REASONS).
_REASON_COLOURS = {
    "joint_limits": "#8c8c8c",
    "range": "#937860",
    "facing": "#dd8452",
    "line_of_sight": "#8172b3",
    "self_collision": "#da8bc3",
    "obstacle": "#000000",
}


def figure_cell_preview(
    candidates_mm: np.ndarray,
    selected_mm: np.ndarray,
    rejected_mm: dict[str, np.ndarray] | None = None,
    tracker_mm: Sequence[float] | None = None,
    boxes: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> Figure:
    """3-D preview of a cell: TCP positions (base frame, mm) and the tracker.

    candidates_mm : (N, 3) measurable candidates (small, faint); selected_mm : (M, 3) the
    selected poses in measuring order (joined by the path in that order); rejected_mm :
    {reason: (K, 3)} rejected poses by first failing reason; tracker_mm : the tracker head;
    boxes : (min, max) corners of axis-aligned obstacle boxes, drawn as wire frames.
    """
    fig = _figure(7.0, 6.0)
    ax = fig.add_subplot(projection="3d")
    cand = np.asarray(candidates_mm, dtype=float).reshape(-1, 3)
    if cand.size:
        ax.scatter(*cand.T, s=2, c=_RANDOM, alpha=0.25, label=f"candidates ({len(cand)})")
    for reason, pts in (rejected_mm or {}).items():
        pts = np.asarray(pts, dtype=float).reshape(-1, 3)
        if pts.size:
            colour = _REASON_COLOURS.get(reason, "#999999")
            ax.scatter(*pts.T, s=4, c=colour, marker="x", alpha=0.5, label=f"{reason} ({len(pts)})")
    sel = np.asarray(selected_mm, dtype=float).reshape(-1, 3)
    if sel.size:
        ax.plot(*sel.T, c=_SELECTED, lw=0.8, alpha=0.7)
        ax.scatter(*sel.T, s=18, c=_SELECTED, label=f"selected, in order ({len(sel)})")
    if tracker_mm is not None:
        ax.scatter(*np.asarray(tracker_mm, dtype=float), s=80, c=_HIGH, marker="^", label="tracker")
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        for a in range(8):
            for b in range(a + 1, 8):
                if np.count_nonzero(corners[a] != corners[b]) == 1:
                    ax.plot(*np.stack([corners[a], corners[b]]).T, c="#555555", lw=0.6)
    ax.scatter([0], [0], [0], s=40, c="k", marker="s", label="robot base")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("TCP positions and the instrument (base frame)")
    ax.legend(loc="upper left", fontsize=7)
    return fig
