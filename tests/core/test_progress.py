"""Progress reports of the selections (core/progress.py): phases, best so far, certified bound,
throttling, and results unchanged by the callback."""

from __future__ import annotations

import math

import numpy as np
import pytest

import core.progress
from core.candidates import generate_candidates
from core.errors import InputError
from core.progress import SELECTION_PHASES, Progress, Reporter
from core.robot import load_example
from core.selection import select_blocks, select_poses
from core.task_space import work_region

MODEL = load_example("seed")
CAND = generate_candidates(MODEL, 400, "position", seed=5)
COUNT = 16
#: Relative slack of "non-decreasing" between values computed two ways (work coordinates with
#: δI vs the exact SVD of the selection), far below any real swap's gain.
SLACK = 1e-9


def _run(criterion: str, method: str, report: bool = True, **kw):
    got: list[Progress] = []
    res = select_poses(
        MODEL,
        CAND.q_deg,
        CAND.kinds,
        COUNT,
        criterion=criterion,
        method=method,
        restarts=4,
        progress=got.append if report else None,
        **kw,
    )
    return res, got


@pytest.fixture
def every_report(monkeypatch):
    """No throttling: every offer is reported (the test sees each intermediate best)."""
    monkeypatch.setattr(core.progress, "PROGRESS_PERIOD_S", 0.0)


def _monotone(values: list[float], larger_is_better: bool) -> bool:
    sign = 1.0 if larger_is_better else -1.0
    pairs = zip(values, values[1:], strict=False)
    return all(sign * (b - a) >= -SLACK * max(1.0, abs(a)) for a, b in pairs)


@pytest.mark.parametrize("method", ["greedy", "exchange", "auto", "relaxation"])
def test_d_reports_phases_a_non_decreasing_best_and_the_result_at_the_end(every_report, method):
    res, got = _run("D", method, bound=True)
    assert len(got) >= 3 and all(p.criterion == "D" for p in got)
    assert {p.phase for p in got} <= set(SELECTION_PHASES) and got[-1].phase == "done"
    assert got[-1].fraction == 1.0 and got[-1].iterations == res.iterations
    best = [p.best for p in got if p.best is not None]
    assert best and _monotone(best, larger_is_better=True), best
    assert got[-1].best == res.criterion_value == res.logdet
    assert got[-1].bound == res.bound.logdet_upper
    for p in got:  # the bound is certified: never below any selection's logdet
        if p.best is not None and p.bound is not None:
            assert p.bound >= p.best - 1e-9
        if p.fraction is not None:
            assert 0.0 <= p.fraction <= 1.0
    iterations = [p.iterations for p in got]
    assert iterations == sorted(iterations)
    elapsed = [p.elapsed_s for p in got]
    assert elapsed == sorted(elapsed) and elapsed[-1] <= res.elapsed_s + 0.1
    if method != "greedy":  # the exchange improved on greedy, and the reports showed it
        assert best[-1] > best[0] or res.iterations == 0
        assert "exchange" in {p.phase for p in got}
    if method == "auto":
        assert {"greedy", "exchange", "bound", "restarts"} <= {p.phase for p in got}


@pytest.mark.parametrize(("criterion", "larger_is_better"), [("E", True), ("A", False)])
def test_e_and_a_best_and_bound_in_the_callers_units(every_report, criterion, larger_is_better):
    # (no monotonicity here: E/A rank selections by the regularized work criterion, and the
    # exact value of the incumbent reported need not follow that order, see core/progress.py)
    res, got = _run(criterion, "auto")
    assert got[-1].best == res.criterion_value and len(got) >= 3
    assert got[-1].bound == res.bound.criterion_bound
    for p in got:
        if p.best is not None and p.bound is not None:
            assert (p.bound >= p.best) if larger_is_better else (p.bound <= p.best)


def test_criterion_i_reports_a_decreasing_variance_above_its_lower_bound(every_report):
    work_q = generate_candidates(MODEL, 20, seed=2).q_deg
    res0 = select_poses(MODEL, CAND.q_deg, CAND.kinds, COUNT, criterion="I", work=work_q)
    got: list[Progress] = []
    res = select_poses(
        MODEL, CAND.q_deg, CAND.kinds, COUNT, criterion="I", work=work_q, progress=got.append
    )
    assert res.selected.tolist() == res0.selected.tolist()
    assert res.criterion_value == res0.criterion_value
    assert got[-1].phase == "done" and got[-1].criterion == "I"
    best = [p.best for p in got if p.best is not None]
    assert _monotone(best, larger_is_better=False), best
    assert got[-1].best == pytest.approx(res.criterion_value, rel=1e-12)
    assert got[-1].bound == res.bound.criterion_bound
    assert all(p.bound <= p.best for p in got if p.best is not None and p.bound is not None)
    assert {"bound", "greedy", "exchange"} <= {p.phase for p in got}
    W = work_region(MODEL, work_q, res.parameters).W
    assert np.all(np.isfinite(W))


@pytest.mark.parametrize(
    ("criterion", "method"), [("D", "auto"), ("D", "exchange"), ("E", "exchange"), ("A", "auto")]
)
def test_the_callback_does_not_change_the_result(criterion, method, monkeypatch):
    monkeypatch.setattr(core.progress, "PROGRESS_PERIOD_S", 0.0)  # as many reports as can be
    with_cb, got = _run(criterion, method)
    without, _ = _run(criterion, method, report=False)
    assert got
    assert with_cb.selected.tolist() == without.selected.tolist()
    assert with_cb.criterion_value == without.criterion_value
    assert with_cb.iterations == without.iterations and with_cb.restarts == without.restarts
    assert (with_cb.bound is None) == (without.bound is None)
    if with_cb.bound is not None:
        assert with_cb.bound.logdet_upper == without.bound.logdet_upper


def test_reports_are_throttled_to_phase_changes_and_the_period():
    res, got = _run("D", "auto")
    changes = 1 + sum(a.phase != b.phase for a, b in zip(got, got[1:], strict=False))
    allowed = changes + res.elapsed_s / core.progress.PROGRESS_PERIOD_S + 2
    assert len(got) <= allowed, (len(got), changes, res.elapsed_s)


def test_select_blocks_takes_it_and_a_non_callable_is_an_input_error():
    U = np.random.default_rng(0).normal(size=(40, 3, 5))
    got: list[Progress] = []
    res = select_blocks(U, 6, method="exchange", progress=got.append)
    assert got[-1].best == res.criterion_value and got[-1].phase == "done"
    with pytest.raises(InputError) as info:
        select_blocks(U, 6, progress=3)  # type: ignore[arg-type]
    assert info.value.field == "progress"


def test_a_reporter_without_callback_reports_nothing_and_keeps_nothing():
    r = Reporter(None)
    assert not r.active and not r.due()
    r.offer(1.0, np.arange(3))
    r.enter("exchange")
    r.emit()
    assert r.best_selection is None and r.reports == 0 and r.best() is None
    got: list[Progress] = []
    r = Reporter(got.append, "D", period_s=math.inf)
    r.enter("greedy")  # phase changes are always sent
    r.offer(2.0, np.arange(3))  # within the period: kept, not sent
    r.set_bound(float("nan"))  # not a bound: ignored
    r.emit()
    assert [p.phase for p in got] == ["greedy", "greedy"] and got[-1].best == 2.0
    assert got[-1].bound is None


def test_a_calibration_reports_its_phases_and_evaluations_and_is_unchanged(monkeypatch):
    from core.estimation import calibrate
    from core.measurements import Noise
    from core.simulation import simulate_measurements

    monkeypatch.setattr(core.progress, "PROGRESS_PERIOD_S", 0.0)
    real, nominal = load_example("seed", "real"), load_example("seed", "nominal")
    q = generate_candidates(nominal, 40, "position", seed=9).q_deg
    noise = Noise(position_mm=0.02, orientation_deg=0.01)
    ms = simulate_measurements(real, q, "position", noise, seed=3)
    got: list[Progress] = []
    res = calibrate(nominal, ms, noise=noise, robust="huber", folds=3, progress=got.append)
    plain = calibrate(nominal, ms, noise=noise, robust="huber", folds=3)
    assert np.array_equal(
        res.model.parameter_vector(res.parameters), plain.model.parameter_vector(plain.parameters)
    )
    assert res.iterations == plain.iterations
    phases = [p.phase for p in got]
    assert phases[-1] == "done" and {"fit", "robust", "assessment"} <= set(phases)
    assert phases.index("fit") < phases.index("robust") < phases.index("assessment")
    evaluations = [p.evaluations or 0 for p in got]
    assert evaluations == sorted(evaluations) and evaluations[-1] > 0
    assert got[-1].iterations == res.iterations and got[-1].best is None
    # the fits outside a reported call count nothing (no reporter is left active)
    assert core.progress.active_reporter() is None
