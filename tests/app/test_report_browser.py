"""The report of a calibration with a gross error, in headless Chromium: the headline is the
inlier RMS, the outlier is named (id, CSV line) and drawn in the outlier colour, the axis
breakdown and the parameter table are in the page (no inner scroll box), the calibrated model
downloads, and the page is named after the calibrated robot."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.plots import OUTLIER_COLOR
from app.report import _fmt
from core.measurement_io import format_measurements_csv
from core.measurement_set import MeasurementSet
from tests.app.browser import CHROMIUM, devtools

from .helpers import candidates, jig_measurements

pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (.ci/run installs it)"
)

_RGB = tuple(int(OUTLIER_COLOR[i : i + 2], 16) for i in (1, 3, 5))
# Pixels of the outlier colour in the first figure (the residuals), counted on a canvas.
_OUTLIER_PIXELS = f"""
(() => {{
  const img = document.querySelector("img.figure");
  const c = document.createElement("canvas");
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  const g = c.getContext("2d"); g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {{
    if (Math.abs(d[i] - {_RGB[0]}) < 40 && Math.abs(d[i + 1] - {_RGB[1]}) < 40
        && Math.abs(d[i + 2] - {_RGB[2]}) < 40) n++;
  }}
  return n;
}})()
"""


def _upload(client: TestClient, gross_mm: float) -> dict:
    poses = candidates(client, 60, "xyz", seed=21)
    meas = jig_measurements(poses, 0.02, seed=4)
    meas[11]["value"] = [meas[11]["value"][0] + gross_mm]
    ms = MeasurementSet.from_lists([m["q"] for m in meas], [m["measure"] for m in meas],
                                   [m["value"] for m in meas])  # fmt: skip
    text = format_measurements_csv(ms, ids=[m["id"] for m in meas])
    r = client.post(
        "/v1/calibrations/csv",
        data={"robot_id": "seed", "noise_position_mm": "0.02"},
        files={"file": ("jig.csv", text, "text/csv")},
    )
    assert r.status_code == 200, r.text
    return r.json()


def _open(client: TestClient, cal: dict, browser, tmp_path: Path, name: str) -> None:
    page = client.get(f"/v1/calibrations/{cal['id']}/report")
    assert page.status_code == 200
    path = tmp_path / f"{name}.html"
    path.write_text(page.text, encoding="utf-8")
    browser.open(path.as_uri())
    browser.wait_for("document.body && document.body.hasAttribute('data-figures-decoded')")


def test_report_headline_outlier_breakdown_download(client: TestClient, tmp_path: Path) -> None:
    cal = _upload(client, gross_mm=2.0)
    outlier = next(r for r in cal["residuals"] if r["outlier"])
    assert outlier["id"] == "c11" and outlier["line"] == 13  # header is line 1
    clean = _upload(client, gross_mm=0.0)
    with devtools(tmp_path / "profile") as browser:
        _open(client, cal, browser, tmp_path, "gross")
        headline = browser.evaluate("document.querySelector('p.headline').innerText")
        inlier = _fmt(cal["rms_after_inliers_mm"], 4)
        assert headline.startswith(f"Inlier RMS after calibration: {inlier} mm"), headline
        assert "outlier(s) left out: c11 (line 13)" in headline
        assert f"all measurements {_fmt(cal['rms_after_mm'], 4)} mm" in headline
        marked = browser.evaluate(_OUTLIER_PIXELS)
        alt = browser.evaluate("document.querySelector('img.figure').alt")
        assert "outliers marked: c11 (line 13)" in alt
        text = browser.evaluate("document.body.innerText")
        assert "Residuals by axis" in text and "RMS inliers (mm)" in text
        # The whole parameter table is laid out in the page: no scrolling ancestor clips it.
        clipped = browser.evaluate(
            "(() => { const t = Array.from(document.querySelectorAll('table')).find("
            "x => x.innerText.includes('|error|/std')); let e = t.parentElement;"
            " while (e) { const o = getComputedStyle(e).overflowY;"
            " if (o === 'auto' || o === 'scroll' || o === 'hidden') return true;"
            " e = e.parentElement; } return false; })()"
        )
        assert clipped is False
        href = browser.evaluate("document.querySelector('a.download').href")
        name = browser.evaluate("document.querySelector('a.download').download")
        assert name == f"{cal['robot_id']}.json"
        model = json.loads(base64.b64decode(href.split(",", 1)[1]))
        assert model == cal["robot"] and model["name"] == "seed-nominal (calibrated)"
        title = browser.evaluate("document.title")
        assert "seed-nominal (calibrated)" in title and cal["robot_id"] in title
        _open(client, clean, browser, tmp_path, "clean")
        assert browser.evaluate(_OUTLIER_PIXELS) < 0.05 * marked  # the colour means outlier
        assert "outlier" not in browser.evaluate("document.querySelector('p.headline').innerText")
    assert marked > 50
