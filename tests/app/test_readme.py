"""The README's walk-through runs as written: its bash block (the same text, read from
README.md) against a served app (uvicorn on a free loopback port, a temporary store), with
``observa`` being this checkout's command line."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.browser import REPO, served_app

HEADING = "### The whole job, step by step"


def walkthrough() -> str:
    """The bash block under the walk-through heading of README.md, verbatim."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    match = re.search(re.escape(HEADING) + r".*?```bash\n(.*?)```", text, re.S)
    assert match, f"README.md has no bash block under {HEADING!r}"
    return match.group(1)


@pytest.mark.skipif(shutil.which("curl") is None, reason="the walk-through uses curl")
def test_readme_walkthrough_runs_as_written(tmp_path: Path) -> None:
    block = walkthrough()
    for step in ("/v1/candidates", "/v1/selections", "plan.csv", "observa simulate",
                 "/v1/calibrations/csv", "/report", "/v1/compensation"):  # fmt: skip
        assert step in block, step
    shim = tmp_path / "bin"
    shim.mkdir()
    (shim / "observa").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m app.cli "$@"\n')
    (shim / "observa").chmod(0o755)
    work = tmp_path / "work"
    work.mkdir()
    with served_app(tmp_path) as base:
        env = {
            **os.environ,
            "OBSERVA_URL": base,
            "PATH": f"{shim}{os.pathsep}{os.environ['PATH']}",
            "PYTHONPATH": str(REPO),
        }
        run = subprocess.run(
            ["bash", "-euo", "pipefail", "-c", block],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    # The plan is what was selected; the upload names the simulated blunder as the outlier.
    selection = json.loads((work / "selection.json").read_text())
    plan = (work / "plan.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in plan[1:]] == [p["id"] for p in selection["poses"]]
    blunder = re.search(r"gross errors at (\S+)", run.stderr)
    assert blunder, run.stderr
    calibration = json.loads((work / "calibration.json").read_text())
    assert calibration["status"] == "converged"
    assert blunder.group(1) in calibration["outliers"]
    assert calibration["rms_after_inliers_mm"] < 0.03 < calibration["rms_after_mm"]
    assert f"inlier RMS {round(calibration['rms_after_inliers_mm'], 4)} mm" in run.stdout
    assert calibration["id"] in (work / "report.html").read_text()
    compensation = json.loads(run.stdout.strip().splitlines()[-1])
    assert compensation["status"] == "converged" and len(compensation["q"]) == 1
