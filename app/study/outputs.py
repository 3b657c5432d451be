"""The study's files: the two figures (PNG), every subset's figures (CSV), the summary (JSON)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from app.study.results import StudyResult

CSV_COLUMNS = (
    "M",
    "source",
    "draw",
    "o1",
    "logdet",
    "predicted_rms_mm",
    "rms_mm",
    "rms_first_mm",
    "poses",
)


def write_outputs(result: StudyResult, folder: str | os.PathLike[str]) -> dict[str, Path]:
    """Write the figures (PNG), the raw numbers (CSV) and the summary (JSON) into ``folder``.

    Returns
    -------
    dict name → path: ``o1_vs_rms``, ``residual_histograms``, ``subsets_csv``, ``summary_json``.
    """
    from app import plots

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "o1_vs_rms": out / "o1_vs_rms.png",
        "residual_histograms": out / "residual_histograms.png",
        "subsets_csv": out / "subsets.csv",
        "summary_json": out / "summary.json",
    }
    summary = result.summary()
    fig = plots.figure_o1_vs_rms(
        sizes=[sr.size for sr in result.sizes],
        o1=[sr.random.o1 for sr in result.sizes],
        rms_mm=[sr.random.rms_mm for sr in result.sizes],
        predicted_rms_mm=[sr.random.predicted_rms_mm for sr in result.sizes],
        selected_o1=[float(sr.selected.o1[0]) for sr in result.sizes],
        selected_rms_mm=[float(sr.selected.rms_mm[0]) for sr in result.sizes],
        selected_predicted_rms_mm=[float(sr.selected.predicted_rms_mm[0]) for sr in result.sizes],
        spearman=[(e["spearman_o1_rms"], e["spearman_o1_predicted_rms"]) for e in summary["sizes"]],
        title=(
            f"{result.robot}: O1 against the RMS TCP error over all {result.pool.n_poses} poses "
            f"(actual: over {result.config.repeats} measurement campaigns; predicted: Cramér–Rao)"
        ),
    )
    plots.save_png(fig, paths["o1_vs_rms"])
    fig = plots.figure_residual_histograms(
        sizes=[sr.size for sr in result.sizes],
        low_errors_mm=[sr.low_errors_mm for sr in result.sizes],
        high_errors_mm=[sr.high_errors_mm for sr in result.sizes],
        low_o1=[
            float(np.nanmin(np.where(sr.random.o1 > 0, sr.random.o1, np.nan)))
            for sr in result.sizes
        ],
        high_o1=[float(np.nanmax(sr.random.o1)) for sr in result.sizes],
        selected_errors_mm=[sr.selected_errors_mm for sr in result.sizes],
        selected_o1=[float(sr.selected.o1[0]) for sr in result.sizes],
        ylabel=f"poses × {result.config.repeats} campaigns",
    )
    plots.save_png(fig, paths["residual_histograms"])
    with open(paths["subsets_csv"], "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(CSV_COLUMNS)
        for sr in result.sizes:
            for source, m in (("random", sr.random), ("selected", sr.selected)):
                for k in range(len(m.o1)):
                    writer.writerow(
                        [
                            sr.size,
                            source,
                            k,
                            f"{m.o1[k]:.6g}",
                            f"{m.logdet[k]:.6g}",
                            f"{m.predicted_rms_mm[k]:.6g}",
                            f"{m.rms_mm[k]:.6g}",
                            f"{m.rms_first_mm[k]:.6g}",
                            " ".join(str(int(i)) for i in m.poses[k]),
                        ]
                    )
    with open(paths["summary_json"], "w") as fh:
        json.dump(summary, fh, indent=2)
        fh.write("\n")
    return paths
