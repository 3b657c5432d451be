"""The seed's study: pool, the Gauss–Newton fast path (core.linearized) against calibrate, the
Cramér–Rao prediction against Monte Carlo, the acceptance claims on a fixed-seed run, outputs
and the command line."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from PIL import Image

from app.study import (
    CSV_COLUMNS,
    StudyConfig,
    _random_subsets,
    _subset_figures,
    gauss_newton_subset,
    jig_pose_pool,
    linearize,
    main,
    run_study,
    tcp_rms_mm,
    write_outputs,
)
from core.estimation import calibrate
from core.identifiability import identify
from core.jacobian import error_propagation, pose_jacobian
from core.kinematics import tcp_positions
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements

NOMINAL = load_example("seed")
REAL = load_example("seed", "real")
NOISE = Noise(position_mm=0.02)


@pytest.fixture(scope="module")
def setting():
    pool = jig_pose_pool(NOMINAL, seed=11)
    ep = error_propagation(NOMINAL, pool.q_deg, pool.kinds)
    names = identify(ep.E, ep.parameters).identifiable
    return pool, list(names)


def test_pool_is_clustered_within_limits_and_reproducible():
    pool = jig_pose_pool(NOMINAL, clusters=6, cluster_size=30, spread_deg=10.0, seed=3)
    assert pool.q_deg.shape == (180, 6) and pool.n_poses == 180
    lim = NOMINAL.joint_limits_deg()
    assert np.all(pool.q_deg >= lim[:, 0]) and np.all(pool.q_deg <= lim[:, 1])
    # Each pose within ±spread of its own cluster's centre, clusters consecutive.
    assert np.all(np.abs(pool.q_deg - pool.centres_deg[pool.cluster]) <= 10.0 + 1e-12)
    assert list(np.bincount(pool.cluster)) == [30] * 6
    assert list(pool.kinds[:6]) == ["x", "y", "z", "x", "y", "z"]
    again = jig_pose_pool(NOMINAL, seed=3)
    assert np.array_equal(again.q_deg, pool.q_deg)
    assert not np.array_equal(jig_pose_pool(NOMINAL, seed=4).q_deg, pool.q_deg)


def test_random_subsets_are_distinct_and_uniform():
    rng = np.random.default_rng(0)
    s = _random_subsets(20, 5, 4000, rng)
    assert s.shape == (4000, 5)
    assert np.all(np.diff(s, axis=1) > 0)  # sorted, no repeats
    counts = np.bincount(s.ravel(), minlength=20)
    assert np.allclose(counts / counts.sum(), 1 / 20, atol=0.01)


def test_gauss_newton_step_matches_calibrate(setting):
    """The fast path, subset by subset: calibrate's optimum within a few per cent of the RMS."""
    pool, names = setting
    q, kinds = pool.q_deg, pool.kinds
    tcp_real = tcp_positions(REAL, q)
    meas = simulate_measurements(REAL, q, kinds, noise=NOISE, seed=5)
    fit = calibrate(NOMINAL, meas, parameters=names, noise=NOISE, robust="none")
    lin = linearize(fit.model, meas, names, NOISE)
    rng = np.random.default_rng(2)
    exact, fast = [], []
    for size in (60, 90, 120):
        for subset in _random_subsets(pool.n_poses, size, 4, rng):
            ref = calibrate(
                NOMINAL, meas.subset(subset), parameters=names, noise=NOISE, robust="none"
            )
            exact.append(tcp_rms_mm(ref.model, q, tcp_real))
            fast.append(tcp_rms_mm(gauss_newton_subset(lin, subset), q, tcp_real))
    exact, fast = np.array(exact), np.array(fast)
    assert np.all(np.abs(fast / exact - 1) < 0.03), np.abs(fast / exact - 1).max()
    # And it is a real fit: far below the nominal model's error.
    assert fast.max() < tcp_rms_mm(NOMINAL, q, tcp_real) / 500


def test_predicted_rms_matches_monte_carlo(setting):
    """Cramér–Rao figure of a subset ≈ RMS over independent measurement campaigns."""
    pool, names = setting
    q, kinds = pool.q_deg, pool.kinds
    ep = error_propagation(NOMINAL, q, kinds, names)
    E_w = ep.E / NOISE.position_mm
    J, _ = pose_jacobian(NOMINAL, q, names, orientation=False)
    subset = np.sort(np.random.default_rng(3).choice(pool.n_poses, 60, replace=False))
    o1, logdet, predicted = _subset_figures(ep.E, E_w, ep.row_pose, J, subset)
    # Independent formula: sqrt(σ² tr((E_SᵀE_S)⁻¹ Σ_j J_jᵀJ_j) / P).
    E_s = ep.E[subset]
    G = np.einsum("pil,pik->lk", J, J)
    direct = np.sqrt(NOISE.position_mm**2 * np.trace(np.linalg.solve(E_s.T @ E_s, G)) / len(q))
    assert predicted == pytest.approx(direct, rel=1e-8)
    s = np.linalg.svd(E_s, compute_uv=False)
    assert o1 == pytest.approx(np.exp(np.mean(np.log(s))) / np.sqrt(60), rel=1e-10)
    tcp_real = tcp_positions(REAL, q)
    sq = []
    for k in range(30):
        meas = simulate_measurements(REAL, q, kinds, noise=NOISE, seed=1000 + k)
        fit = calibrate(NOMINAL, meas, parameters=names, noise=NOISE, robust="none")
        lin = linearize(fit.model, meas, names, NOISE)
        sq.append(tcp_rms_mm(gauss_newton_subset(lin, subset), q, tcp_real) ** 2)
    assert np.sqrt(np.mean(sq)) == pytest.approx(predicted, rel=0.2)


# Seeds 0–9 all pass every check with this configuration (Spearman(O1, actual) at M = 120
# between −0.06 and −0.30); seed 1 is used.
ACCEPTANCE = StudyConfig(
    sizes=(60, 90, 120),
    draws=200,
    repeats=3,
    seed=1,
    estimator="gauss-newton",
    selection_method="auto",
    selection_time_limit_s=20.0,
)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    result = run_study(NOMINAL, REAL, ACCEPTANCE, progress=False, robot_name="seed")
    out = tmp_path_factory.mktemp("study")
    return result, write_outputs(result, out)


def test_study_shows_what_the_paper_claims(study):
    result, paths = study
    summary = json.loads(paths["summary_json"].read_text())
    assert [e["M"] for e in summary["sizes"]] == [60, 90, 120]
    for e in summary["sizes"]:
        assert e["draws"] == 200
        # O1 ranks the error left after calibration: actual and expected.
        assert e["spearman_o1_rms"] < 0, e
        assert e["spearman_o1_predicted_rms"] <= -0.8, e
        assert e["top_decile_o1_median_rms_mm"] < e["bottom_decile_o1_median_rms_mm"], e
        # The product's selection is at or beyond the best random O1, and its predicted RMS
        # below the best random decile's.
        sel = e["selected"]
        assert sel["o1"] >= e["random_best_o1"], e
        assert sel["predicted_rms_mm"] < e["random_predicted_rms_p10_mm"], e
        assert len(sel["poses"]) == e["M"] and len(set(sel["poses"])) == e["M"]
        assert all(e["checks"].values())
    assert summary["all_checks_pass"]
    # Calibration works at all: every subset far below the nominal model's error.
    pool = summary["pool"]
    assert pool["nominal_rms_mm"] > 10 and pool["rms_all_poses_mm"] < 0.05
    for sr in result.sizes:
        assert np.all(sr.random.rms_mm < 0.2)
        # Histogram data: every pool pose after every campaign's calibration.
        for errors in (sr.low_errors_mm, sr.high_errors_mm, sr.selected_errors_mm):
            assert errors.shape == (3 * 180,) and np.all(errors >= 0)
        rms_high = np.sqrt(np.mean(sr.high_errors_mm**2))
        assert rms_high == pytest.approx(sr.random.rms_mm[np.nanargmax(sr.random.o1)], rel=1e-9)
    # More poses, less error (median over the random subsets).
    medians = [e["random_median_rms_mm"] for e in summary["sizes"]]
    assert medians[0] > medians[1] > medians[2]


def test_study_summary_matches_raw_numbers(study):
    """The summary's statistics recomputed from the CSV."""
    from scipy.stats import spearmanr

    result, paths = study
    with open(paths["subsets_csv"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert len(rows) == 3 * (200 + 1)
    summary = json.loads(paths["summary_json"].read_text())
    for e in summary["sizes"]:
        rand = [r for r in rows if int(r["M"]) == e["M"] and r["source"] == "random"]
        o1 = np.array([float(r["o1"]) for r in rand])
        rms = np.array([float(r["rms_mm"]) for r in rand])
        pred = np.array([float(r["predicted_rms_mm"]) for r in rand])
        assert spearmanr(o1, rms).statistic == pytest.approx(e["spearman_o1_rms"], abs=1e-3)
        assert spearmanr(o1, pred).statistic == pytest.approx(
            e["spearman_o1_predicted_rms"], abs=1e-3
        )
        top = np.argsort(o1)[-20:]
        assert np.median(rms[top]) == pytest.approx(e["top_decile_o1_median_rms_mm"], rel=1e-4)
        assert len({r["poses"] for r in rand}) > 190  # distinct draws
        (sel,) = [r for r in rows if int(r["M"]) == e["M"] and r["source"] == "selected"]
        assert [int(i) for i in sel["poses"].split()] == e["selected"]["poses"]


def test_study_figures_are_real_pngs(study):
    _, paths = study
    for key, min_w, min_h in (("o1_vs_rms", 900, 500), ("residual_histograms", 900, 250)):
        path = paths[key]
        assert path.stat().st_size > 20_000
        img = Image.open(path)
        assert img.format == "PNG" and img.width >= min_w and img.height >= min_h
        colours = np.unique(np.asarray(img.convert("RGB")).reshape(-1, 3), axis=0)
        assert len(colours) > 100


def test_calibrate_estimator_agrees_with_fast_path():
    """The exact path (calibrate per subset, 2 worker processes) on the same subsets."""
    base = dict(sizes=(60,), draws=8, repeats=1, seed=4, selection_method="exchange", workers=2)
    exact = run_study(NOMINAL, REAL, StudyConfig(estimator="calibrate", **base), progress=False)
    fast = run_study(NOMINAL, REAL, StudyConfig(estimator="gauss-newton", **base), progress=False)
    a, b = exact.sizes[0], fast.sizes[0]
    assert np.array_equal(a.random.poses, b.random.poses)
    assert np.array_equal(a.random.o1, b.random.o1)
    assert np.allclose(a.random.rms_mm, b.random.rms_mm, rtol=0.03)
    assert np.allclose(a.selected.rms_mm, b.selected.rms_mm, rtol=0.03)


def test_config_rejects_bad_options():
    with pytest.raises(ValueError, match="sizes"):
        StudyConfig(sizes=(200,))
    with pytest.raises(ValueError, match="estimator"):
        StudyConfig(estimator="magic")
    with pytest.raises(ValueError, match="noise_mm"):
        StudyConfig(noise_mm=0.0)


def test_command_line(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "--sizes", "40",
            "--draws", "30",
            "--repeats", "1",
            "--estimator", "gauss-newton",
            "--selection-method", "exchange",
            "--no-progress",
            "--out", str(out),
        ]
    )  # fmt: skip
    assert code == 0
    assert {p.name for p in out.iterdir()} == {
        "o1_vs_rms.png",
        "residual_histograms.png",
        "subsets.csv",
        "summary.json",
    }
    printed = capsys.readouterr().out
    assert "Spearman" in printed and str(out) in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["draws"] == 30 and summary["sizes"][0]["M"] == 40
    # A robot JSON file with nominal and real; a bad robot is an exit code 2 with a message.
    pair = tmp_path / "robot.json"
    pair.write_text(json.dumps({"nominal": NOMINAL.to_dict(), "real": REAL.to_dict()}))
    code = main(
        ["--robot", str(pair), "--sizes", "40", "--draws", "10", "--repeats", "1",
         "--estimator", "gauss-newton", "--selection-method", "exchange", "--no-progress",
         "--out", str(tmp_path / "out2")]
    )  # fmt: skip
    assert code == 0
    assert main(["--robot", "nope", "--no-progress"]) == 2
    assert "neither an example" in capsys.readouterr().err


def test_command_line_with_stored_robots(tmp_path, capsys):
    """stored:<id> reads robots from the service's store (e.g. a calibrated model)."""
    from app.db import Store

    url = f"sqlite:///{tmp_path / 'store.db'}"
    store = Store.open(url)
    try:
        nominal_id = store.put_robot(NOMINAL.to_dict())
        real_id = store.put_robot(REAL.to_dict())
    finally:
        store.close()
    args = ["--sizes", "40", "--draws", "10", "--repeats", "1", "--estimator", "gauss-newton",
            "--selection-method", "exchange", "--no-progress", "--database-url", url]  # fmt: skip
    out = tmp_path / "out"
    code = main(
        ["--robot", f"stored:{nominal_id}", "--real", f"stored:{real_id}", "--out", str(out)] + args
    )
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pool"]["nominal_rms_mm"] > 10  # the real robot is the stored "real" one
    assert main(["--robot", f"stored:{nominal_id}", "--out", str(out)] + args) == 2
    assert "needs --real" in capsys.readouterr().err
    assert main(["--robot", "stored:nope", "--real", "seed", "--out", str(out)] + args) == 2
    assert "no robot with id 'nope'" in capsys.readouterr().err
    missing = f"sqlite:///{tmp_path / 'missing.db'}"
    bad = args[:-1] + [missing]
    assert main(["--robot", "stored:x", "--real", "seed", "--out", str(out)] + bad) == 2
    assert "no service store" in capsys.readouterr().err
    assert not (tmp_path / "missing.db").exists()
