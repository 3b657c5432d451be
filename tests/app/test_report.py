"""The HTML report of a stored calibration: content from a real calibrate run, robustness to
missing keys, and rendering in headless Chromium (figures decoded, screenshot taken)."""

from __future__ import annotations

import base64
import html
import io
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.report import render_calibration_report
from app.schemas.calibrations import CalibrationResponse
from core.estimation import calibrate
from core.jacobian import error_propagation
from core.measurements import Noise
from core.observability import observability_indices
from core.robot import load_example
from core.simulation import simulate_measurements

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _assessment(result, nominal, ids, kinds) -> dict:
    """The verdict, findings, validation and model-selection keys of the stored response."""
    body = CalibrationResponse.from_result(
        result,
        id="cal-test-1",
        created_at="2026-12-13T20:00:00Z",
        robot=result.model.to_dict(),
        robot_id="cal-x",
        nominal=nominal,
        nominal_robot_id=None,
        ids=ids,
        kinds=kinds,
        robust="none",
        analysis=None,
    ).model_dump(mode="json")
    return {k: body[k] for k in ("verdict", "findings", "validation", "model_selection")}


def _stored_calibration() -> dict:
    """A calibration dict shaped like GET /v1/calibrations/{id}, from core calibrate."""
    nominal, real = load_example("seed"), load_example("seed", "real")
    rng = np.random.default_rng(7)
    limits = nominal.joint_limits_deg()
    q = rng.uniform(limits[:, 0] * 0.8, limits[:, 1] * 0.8, size=(40, 6))
    kinds = np.array(["x", "y", "z"])[np.arange(40) % 3]
    noise = Noise(position_mm=0.02)
    meas = simulate_measurements(real, q, kinds, noise=noise, seed=3)
    result = calibrate(nominal, meas, noise=noise, folds=5)
    E = error_propagation(result.model, q, kinds, list(result.parameters)).E
    indices = observability_indices(E, len(q)).as_dict()
    return {
        "id": "cal-test-1",
        "created_at": "2026-12-13T20:00:00Z",
        "robot": result.model.to_dict(),
        "nominal": nominal.to_dict(),
        "estimates": [
            {"name": e.name, "nominal": e.nominal, "estimate": e.estimate, "std": e.std}
            for e in result.estimates
        ],
        "parameters": list(result.parameters),
        "unidentifiable": list(result.unidentifiable),
        "dependencies": [
            {
                "name": d.name,
                "combination": list(d.combination),
                "coefficients": list(d.coefficients),
            }
            for d in result.dependencies
        ],
        "correlation": result.correlation.tolist(),
        "indices": indices,
        "residuals": [
            {
                "id": str(i),
                "measure": str(kinds[i]),
                "before_mm": float(result.residuals_before[i]),
                "after_mm": float(result.residuals_after[i]),
                "outlier": False,
            }
            for i in range(len(q))
        ],
        "rms_before_mm": result.rms_before_mm,
        "rms_after_mm": result.rms_after_mm,
        "max_before_mm": result.max_before_mm,
        "max_after_mm": result.max_after_mm,
        "converged": result.converged,
        "iterations": result.iterations,
        "status": result.status,
        "message": result.message,
        "warnings": list(result.warnings),
        **_assessment(result, nominal, [str(i) for i in range(len(q))], list(kinds)),
    }


@pytest.fixture(scope="module")
def stored() -> dict:
    return _stored_calibration()


def _images(page: str) -> list[bytes]:
    uris = re.findall(r'<img class="figure"[^>]*src="data:image/png;base64,([^"]+)"', page)
    return [base64.b64decode(u) for u in uris]


def test_report_shows_the_calibration(stored):
    page = render_calibration_report(stored)
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    # Every estimated parameter is in the table with its standard error.
    for e in stored["estimates"]:
        assert f">{e['name']}<" in page
    first = stored["estimates"][0]
    assert f"{first['std']:.4f}".rstrip("0")[:5] in page
    # The RMS before/after and the indices are shown.
    assert f"{stored['rms_after_mm']:.4f}".rstrip("0")[:5] in page
    assert "O1" in page and "logdet" in page
    for name in stored["unidentifiable"]:
        assert f">{name}<" in page
    # The verdict with every check's reason, and the cross-validated RMS before / after.
    assert 'id="verdict"' in page and stored["verdict"]["grade"] in page
    for reason in stored["verdict"]["reasons"]:
        assert html.escape(reason, quote=True) in page
    val = stored["validation"]
    assert f"{val['rms_after_mm']:.4g}" in page and f"{val['rms_before_mm']:.4g}" in page
    # Residuals, parameter errors and correlation: three decodable PNGs of real size.
    images = _images(page)
    assert len(images) == 3
    for data in images:
        img = Image.open(io.BytesIO(data))
        assert img.format == "PNG" and img.width >= 300 and img.height >= 200
    # No network: nothing loaded from http(s).
    assert not re.search(r'(src|href)="https?:', page)


def test_report_escapes_text(stored):
    cal = dict(stored, id="<script>alert(1)</script>", message="a < b & c")
    page = render_calibration_report(cal)
    assert "<script>alert(1)</script>" not in page
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page and "a &lt; b &amp; c" in page


@pytest.mark.parametrize(
    "drop",
    [
        ("residuals",),
        ("correlation", "indices", "dependencies"),
        ("estimates", "correlation"),
        tuple(
            [
                "residuals",
                "estimates",
                "correlation",
                "indices",
                "unidentifiable",
                "rms_before_mm",
                "converged",
            ]
        ),
    ],
)
def test_report_without_optional_keys(stored, drop):
    cal = {k: v for k, v in stored.items() if k not in drop}
    page = render_calibration_report(cal)
    assert "cal-test-1" in page
    n_expected = ("residuals" not in drop) + ("estimates" not in drop) * (
        1 + ("correlation" not in drop)
    )
    assert len(_images(page)) == n_expected


def test_report_of_minimal_and_odd_input():
    page = render_calibration_report(
        {
            "id": "x",
            "estimates": [{"name": "j2.a", "nominal": 350, "estimate": 352.7, "std": None}],
            "residuals_before": [[1.0, 2.0, 2.0], [3.0]],
            "residuals_after": [[0.01, None, 0.0], [0.02]],
            "rms_after_mm": float("nan"),
            "indices": {"O1": 3.2},
        }
    )
    assert ">j2.a<" in page and "—" in page  # null std shown as a dash
    assert len(_images(page)) == 2
    assert render_calibration_report({}).startswith("<!DOCTYPE html>")


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)")
def test_report_renders_in_headless_chromium(stored, tmp_path: Path):
    page_path = tmp_path / "report.html"
    page_path.write_text(render_calibration_report(stored), encoding="utf-8")
    flags = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--virtual-time-budget=5000",
    ]
    url = page_path.as_uri()
    dom = subprocess.run(
        flags + [f"--user-data-dir={tmp_path / 'profile-dom'}", "--dump-dom", url],
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    # The page's script ran after load and counted every figure as decoded by the browser.
    match = re.search(r'data-figures-decoded="(\d+)"', dom.stdout)
    total = re.search(r'data-figures="(\d+)"', dom.stdout)
    assert match and total, dom.stdout[:500]
    assert int(total.group(1)) == 3 and int(match.group(1)) == 3
    assert dom.stdout.count('src="data:image/png;base64,') == 3
    # The verdict and the held-out (cross-validated) RMS are on the rendered page.
    grade = stored["verdict"]["grade"]
    assert f'data-grade="{grade}">{grade}</span>' in dom.stdout
    assert "5-fold cross-validation" in dom.stdout
    assert f"{stored['validation']['rms_after_mm']:.4g}" in dom.stdout
    shot = tmp_path / "report.png"
    run = subprocess.run(
        flags
        + [
            f"--user-data-dir={tmp_path / 'profile-shot'}",
            f"--screenshot={shot}",
            "--window-size=1200,2000",
            url,
        ],
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    img = Image.open(shot)
    assert img.size == (1200, 2000)
    # Not a blank page: the rendered figures and text give many distinct colours.
    pixels = np.asarray(img.convert("RGB")).reshape(-1, 3)
    assert len(np.unique(pixels[::7], axis=0)) > 50
    assert shot.stat().st_size > 30_000
