"""Figures: real PNGs of the expected size with content, from plain arrays, NaN-tolerant."""

from __future__ import annotations

import base64
import io

import numpy as np
from PIL import Image

from app import plots


def _png(fig, dpi=plots.DPI) -> Image.Image:
    data = plots.png_bytes(fig, dpi)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return Image.open(io.BytesIO(data))


def _distinct_colours(img: Image.Image) -> int:
    return len(np.unique(np.asarray(img.convert("RGB")).reshape(-1, 3), axis=0))


def _study_arrays(rng, sizes=(60, 90)):
    o1 = [rng.uniform(3.0, 3.5, 80) for _ in sizes]
    pred = [0.1 / x + rng.normal(0, 1e-3, x.size) for x in o1]
    rms = [p * rng.uniform(0.7, 1.3, p.size) for p in pred]
    return o1, rms, pred


def test_o1_vs_rms_figure_size_and_content():
    rng = np.random.default_rng(0)
    o1, rms, pred = _study_arrays(rng)
    o1[0][3] = np.nan  # a rank-deficient subset must not break the figure
    rms[1][5] = np.inf
    fig = plots.figure_o1_vs_rms(
        [60, 90],
        o1,
        rms,
        pred,
        [3.7, 3.8],
        [0.02, 0.019],
        [0.021, 0.018],
        spearman=[(-0.5, -0.9), (None, -0.95)],
        title="test",
    )
    axes = fig.get_axes()
    assert len(axes) == 4
    # The selected set is drawn in each panel at its coordinates.
    offsets = axes[0].collections[1].get_offsets()
    assert np.allclose(offsets, [[3.7, 0.02]])
    assert "ρ(O1, actual) = -0.50" in axes[0].get_title()
    assert "n/a" in axes[1].get_title()
    img = _png(fig)
    w, h = fig.get_size_inches() * plots.DPI
    assert img.size == (round(w), round(h))
    assert img.width >= 600 and img.height >= 500
    assert _distinct_colours(img) > 100


def test_residual_histograms_figure():
    rng = np.random.default_rng(1)
    low = [np.abs(rng.normal(0, 0.05, 180)) for _ in range(3)]
    high = [np.abs(rng.normal(0, 0.02, 180)) for _ in range(3)]
    sel = [np.abs(rng.normal(0, 0.015, 180)) for _ in range(3)]
    fig = plots.figure_residual_histograms(
        [60, 90, 120], low, high, [2.9, 3.0, 3.1], [3.4, 3.5, 3.6], sel, [3.7, 3.7, 3.7]
    )
    axes = fig.get_axes()
    assert len(axes) == 3
    # One step histogram per series, each counting every pose.
    for ax in axes:
        assert len(ax.patches) == 3
    img = _png(fig)
    assert img.width >= 900 and img.height >= 250 and _distinct_colours(img) > 50


def test_calibration_figures():
    rng = np.random.default_rng(2)
    before = np.abs(rng.normal(0, 20, 50))
    after = np.abs(rng.normal(0, 0.02, 50))
    fig = plots.figure_calibration_residuals(before, after)
    assert fig.get_axes()[0].get_yscale() == "log"  # 3 decades apart
    assert _png(fig).width >= 700
    names = ["j1.d", "j2.a", "j2.theta", "tool.x"]
    fig = plots.figure_parameter_errors(
        names,
        np.array([1.2, -0.5, 0.3, 0.8]),
        np.array([0.01, np.nan, 0.001, 0.02]),
        np.array([False, False, True, False]),
    )
    assert len(fig.get_axes()) == 2  # lengths and angles on separate axes
    assert [t.get_text() for t in fig.get_axes()[1].get_yticklabels()] == ["j2.theta"]
    c = np.eye(4)
    c[0, 1] = c[1, 0] = 0.9
    c[2, 3] = np.nan
    img = _png(plots.figure_correlation(names, c))
    assert img.width >= 300 and _distinct_colours(img) > 20


def test_data_uri_and_file(tmp_path):
    fig = plots.figure_calibration_residuals(np.ones(5), np.full(5, 0.5))
    uri = plots.png_data_uri(fig)
    assert uri.startswith("data:image/png;base64,")
    assert base64.b64decode(uri.split(",", 1)[1]) == plots.png_bytes(fig)
    path = tmp_path / "f.png"
    plots.save_png(fig, path, dpi=50)
    img = Image.open(path)
    assert img.size == (round(9.5 * 50), round(3.4 * 50))


def test_no_pyplot_state():
    """Figures are built without pyplot: no global figure list, no display backend needed."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; from app import plots; "
        "plots.png_bytes(plots.figure_correlation(['a', 'b'], np.eye(2))); "
        "print('matplotlib.pyplot' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PATH": "", "MPLBACKEND": "", "DISPLAY": ""} | {"PYTHONPATH": "."},
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_cell_preview_is_a_png() -> None:
    from app.plots import figure_cell_preview, png_bytes

    rng = np.random.default_rng(0)
    fig = figure_cell_preview(
        rng.normal(size=(50, 3)) * 300,
        rng.normal(size=(8, 3)) * 300,
        {"facing": rng.normal(size=(20, 3)) * 300, "obstacle": np.empty((0, 3))},
        tracker_mm=(2500, 0, 300),
        boxes=[(np.array([400, -300, -700]), np.array([800, 300, -250]))],
    )
    data = png_bytes(fig)
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_residual_bins_fit_the_inliers():
    """One 2 mm outlier must not squeeze 0.02 mm residuals into one bin: the histogram is of
    the inliers, with bins over their range."""
    from app.plots import MAX_BINS, residual_bins

    inliers = np.abs(np.random.default_rng(0).normal(0, 0.02, 60))
    edges = residual_bins(inliers)
    assert edges[0] == inliers.min() and edges[-1] == inliers.max()
    counts, _ = np.histogram(inliers, edges)
    assert 5 <= len(counts) <= MAX_BINS and counts.max() < 0.5 * len(inliers)
    assert len(residual_bins(np.abs(np.random.default_rng(1).normal(0, 1, 10**5)))) - 1 == MAX_BINS
    assert len(residual_bins(np.array([0.3, 0.3]))) == 2 and len(residual_bins(np.array([]))) == 2
