"""Candidate generation: joint limits, kinds, TCP box, reproducibility, coverage."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import qmc

from core.candidates import (
    InfeasibleCellError,
    expand_kinds,
    generate_candidates,
    generate_feasible_candidates,
)
from core.feasibility import Cell, check_poses
from core.geometry import Box
from core.instrument import InstrumentError, Jig, Tracker
from core.kinematics import tcp_positions
from core.robot import load_example


@pytest.mark.parametrize("name", ["seed", "puma560", "ur10"])
def test_within_joint_limits_and_tcp_consistent(name):
    model = load_example(name)
    c = generate_candidates(model, 500, seed=1)
    lim = model.joint_limits_deg()
    assert c.q_deg.shape == (500, model.n_joints) and c.generated == c.requested == 500
    assert np.all(c.q_deg >= lim[:, 0]) and np.all(c.q_deg <= lim[:, 1])
    assert np.allclose(c.tcp_mm, tcp_positions(model, c.q_deg))
    assert np.all(c.kinds == "position") and c.warnings == ()


def test_same_seed_same_candidates():
    model = load_example("seed")
    a = generate_candidates(model, 100, seed=7)
    b = generate_candidates(model, 100, seed=7)
    c = generate_candidates(model, 100, seed=8)
    assert np.array_equal(a.q_deg, b.q_deg)
    assert not np.allclose(a.q_deg, c.q_deg)


def test_quasi_random_covers_joint_space_better_than_uniform_draws():
    model = load_example("seed")
    lim = model.joint_limits_deg()
    c = generate_candidates(model, 512, seed=3)
    unit = (c.q_deg - lim[:, 0]) / (lim[:, 1] - lim[:, 0])
    rng = np.random.default_rng(3)
    uniform = [qmc.discrepancy(rng.random((512, 6))) for _ in range(5)]
    assert qmc.discrepancy(unit) < min(uniform)


def test_kinds_patterns():
    assert expand_kinds("xyz", 5).tolist() == ["x", "y", "z", "x", "y"]
    assert expand_kinds("xz", 3).tolist() == ["x", "z", "x"]
    assert expand_kinds("pose", 2).tolist() == ["pose", "pose"]
    assert expand_kinds(["pose", "x"], 3).tolist() == ["pose", "x", "pose"]
    c = generate_candidates(load_example("seed"), 7, kinds="xyz", seed=0)
    assert c.kinds.tolist() == ["x", "y", "z", "x", "y", "z", "x"]
    for bad in ("xq", "positions", []):
        with pytest.raises(ValueError, match="measure"):
            expand_kinds(bad, 3)


def test_box_filters_tcp():
    model = load_example("seed")
    lo, hi = [0.0, -300.0, 0.0], [600.0, 300.0, 600.0]
    c = generate_candidates(model, 200, seed=2, box_min_mm=lo, box_max_mm=hi)
    assert c.generated == 200 and c.draws > 200
    assert np.all(c.tcp_mm >= lo) and np.all(c.tcp_mm <= hi)
    assert np.allclose(c.tcp_mm, tcp_positions(model, c.q_deg))


def test_box_too_small_warns_and_returns_what_it_found():
    model = load_example("seed")
    c = generate_candidates(
        model, 50, seed=2, box_min_mm=[0, 0, 0], box_max_mm=[5, 5, 5], max_draws=5000
    )
    assert c.generated < 50 and c.draws == 5000
    assert c.q_deg.shape == (c.generated, 6) and c.kinds.shape == (c.generated,)
    assert c.warnings and "box" in c.warnings[0]


def test_bad_arguments_name_the_field():
    model = load_example("seed")
    with pytest.raises(ValueError, match="count"):
        generate_candidates(model, 0)
    with pytest.raises(ValueError, match="count"):
        generate_candidates(model, 2.5)
    with pytest.raises(ValueError, match="box.max"):
        generate_candidates(model, 5, box_min_mm=[0, 0, 0])
    with pytest.raises(ValueError, match="box.max"):
        generate_candidates(model, 5, box_min_mm=[0, 0, 0], box_max_mm=[1, -1, 1])
    with pytest.raises(ValueError, match="box.min"):
        generate_candidates(model, 5, box_min_mm=[0, 0], box_max_mm=[1, 1, 1])
    with pytest.raises(ValueError, match="box.min"):
        generate_candidates(model, 5, box_min_mm=[0, np.nan, 0], box_max_mm=[1, 1, 1])
    with pytest.raises(ValueError, match="max_draws"):
        generate_candidates(model, 5, box_min_mm=[0, 0, 0], box_max_mm=[1, 1, 1], max_draws=2)


# ---------------------------------------------------------------- candidates the cell can measure
def _cell():

    return Cell(
        link_radii_mm=[80, 60, 50, 45, 45, 40],
        obstacles=(
            Box(min_mm=(-2000, -2000, -700), max_mm=(2000, 2000, -500), name="floor"),
            Box(min_mm=(350, -250, -500), max_mm=(750, 250, -150), name="fixture"),
        ),
        clearance_mm=10.0,
        instrument=Tracker(position_mm=(2500, 0, 200), reflector_axis=(0, 0, 1)),
    )


def test_feasible_candidates_all_pass_and_rejections_are_counted() -> None:

    model = load_example("seed")
    cell = _cell()
    out = generate_feasible_candidates(model, 300, cell, kinds="xyz", seed=4)
    assert out.q_deg.shape == (300, 6)
    assert check_poses(model, out.q_deg, cell).feasible.all()
    assert out.kinds[:3].tolist() == ["x", "y", "z"]
    # Every draw is either kept (up to the count) or rejected for one reason.
    assert sum(out.rejected.values()) + 300 <= out.draws
    assert out.rejected["facing"] > 0 and out.rejected["joint_limits"] == 0
    again = generate_feasible_candidates(model, 300, cell, kinds="xyz", seed=4)
    np.testing.assert_array_equal(again.q_deg, out.q_deg)


def test_feasible_candidates_draws_are_bounded_with_a_clear_error() -> None:

    # A tracker 100 km away is out of its 40 m range for every pose.
    cell = Cell(instrument=Tracker(position_mm=(1e8, 0, 0)))
    with pytest.raises(InfeasibleCellError) as err:
        generate_feasible_candidates(load_example("seed"), 5, cell, max_draws=5000)
    assert err.value.field == "count"
    assert "range 5000" in err.value.message


def test_feasible_candidates_jig_measures_its_coordinates() -> None:

    jig = Jig(box_min_mm=(0, -600, 0), box_max_mm=(900, 600, 900), measures=("x", "z"))
    out = generate_feasible_candidates(load_example("seed"), 20, Cell(instrument=jig), seed=1)
    assert out.kinds[:4].tolist() == ["x", "z", "x", "z"]
    assert np.all((out.tcp_mm >= [0, -600, 0]) & (out.tcp_mm <= [900, 600, 900]))
    with pytest.raises(InstrumentError):
        generate_feasible_candidates(load_example("seed"), 5, Cell(instrument=jig), kinds="y")
