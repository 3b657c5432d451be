"""Benchmark of measurable candidates and the measuring order (issue 14).

Run from the repository root::

    python3 bench/candidates.py            # N = 10,000, M = 60
    python3 bench/candidates.py --n 2000 --m 30

The cell: the seed robot (6-DoF, link capsules of 80, 60, 50, 45, 45, 40 mm), a floor, a fixture
box in front of the robot and a tracker stand, 10 mm clearance, a laser tracker 2.5 m away with
a 30° SMR at the TCP whose axis points at the tracker at the home pose (q = 0). It prints

1. feasibility checks per second at N (``core.feasibility.check_poses``: joint limits, range,
   facing, line of sight, self-collision, obstacles; median of ``--repeat`` runs), with every
   check on every pose and short-circuited (the default);
2. the seconds to draw N measurable candidates (``generate_feasible_candidates``) and the
   rejected draws by reason;
3. the seconds of ``select_poses`` (D, auto) choosing M of them;
4. the measuring order (``core.ordering.order_poses``, from and back to the home pose): travel
   time of the selection order, of the solver's order at ``--order-s`` and at 4× that limit,
   and the moves found colliding.

BLAS runs single-threaded (as in bench/selection.py: faster on 2 shared cores).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

_ARGS = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
_ARGS.add_argument("--n", type=int, default=10_000, help="candidates")
_ARGS.add_argument("--m", type=int, default=60, help="poses selected")
_ARGS.add_argument("--repeat", type=int, default=5, help="runs of the feasibility check")
_ARGS.add_argument("--order-s", type=float, default=2.0, help="ordering time limit (s)")
_ARGS.add_argument("--selection-s", type=float, default=30.0, help="selection time limit (s)")
_ARGS.add_argument("--seed", type=int, default=0)
ARGS = _ARGS.parse_args()
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
from scipy.stats import qmc  # noqa: E402

from core.candidates import generate_feasible_candidates  # noqa: E402
from core.feasibility import Cell, check_poses  # noqa: E402
from core.geometry import Box  # noqa: E402
from core.instrument import Tracker  # noqa: E402
from core.kinematics import forward_kinematics  # noqa: E402
from core.ordering import order_poses  # noqa: E402
from core.robot import load_example  # noqa: E402
from core.selection import select_poses  # noqa: E402

#: Joint speed limits of a mid-size arm (degrees per second).
SPEEDS_DEG_S = (150.0, 150.0, 150.0, 300.0, 300.0, 400.0)


def cell(model) -> Cell:
    """The benchmark cell (module docstring); the SMR faces the tracker at the home pose."""
    tracker_mm = np.array([2500.0, 0.0, 300.0])
    home = forward_kinematics(model, np.zeros(model.n_joints))[0]
    axis = home[:3, :3].T @ (tracker_mm - home[:3, 3])
    return Cell(
        link_radii_mm=(80.0, 60.0, 50.0, 45.0, 45.0, 40.0),
        obstacles=(
            Box(min_mm=(-3000, -3000, -900), max_mm=(3000, 3000, -700), name="floor"),
            Box(min_mm=(450, -300, -700), max_mm=(850, 300, -250), name="fixture"),
            Box(min_mm=(2400, -150, -700), max_mm=(2600, 150, 150), name="tracker stand"),
        ),
        clearance_mm=10.0,
        instrument=Tracker(
            position_mm=tuple(tracker_mm),
            range_mm=(500.0, 20_000.0),
            reflector_mm=(0.0, 0.0, 0.0),
            reflector_axis=tuple(axis),
            half_angle_deg=30.0,
        ),
    )


def main() -> None:
    model = load_example("seed")
    the_cell = cell(model)
    limits = model.joint_limits_deg()
    sobol = qmc.Sobol(model.n_joints, seed=ARGS.seed)
    unit = sobol.random_base2(int(np.ceil(np.log2(ARGS.n))))[: ARGS.n]
    q = qmc.scale(unit, limits[:, 0], limits[:, 1])
    print(f"feasibility, seed robot, 6 capsules + 3 boxes + tracker, N = {ARGS.n}:")
    for short in (False, True):
        times = []
        for _ in range(ARGS.repeat):
            start = time.perf_counter()
            res = check_poses(model, q, the_cell, short_circuit=short)
            times.append(time.perf_counter() - start)
        t = statistics.median(times)
        what = "later checks only where earlier passed" if short else "every check, every pose"
        print(
            f"  {t:.3f} s per check of N poses ({what}; median of {ARGS.repeat}), "
            f"{ARGS.n / t:,.0f} poses/s"
        )
    print(f"  measurable {int(res.feasible.sum())}; first failing reason: {res.counts}")

    start = time.perf_counter()
    cands = generate_feasible_candidates(model, ARGS.n, the_cell, kinds="position", seed=1)
    t_gen = time.perf_counter() - start
    print(f"feasible candidates: {ARGS.n} in {t_gen:.2f} s from {cands.draws} draws")
    print(f"  rejected: {cands.rejected}")

    start = time.perf_counter()
    sel = select_poses(
        model, cands.q_deg, "position", ARGS.m, time_limit_s=ARGS.selection_s, seed=0
    )
    t_sel = time.perf_counter() - start
    print(
        f"selection (D, auto) of M = {ARGS.m} from N = {ARGS.n} measurable: {t_sel:.2f} s, "
        f"status {sel.status}"
    )
    chosen = cands.q_deg[np.asarray(sel.selected)]
    assert check_poses(model, chosen, the_cell).feasible.all()

    home = np.clip(np.zeros(model.n_joints), limits[:, 0], limits[:, 1])
    base = dict(joint_speed_deg_s=SPEEDS_DEG_S, home_deg=home, model=model, cell=the_cell)
    short = order_poses(chosen, time_limit_s=ARGS.order_s, **base)
    long = order_poses(chosen, time_limit_s=4 * ARGS.order_s, **base)
    print(f"measuring order of the M = {ARGS.m} poses (home → poses → home):")
    print(f"  selection order      {short.given_travel_s:8.2f} s")
    print(
        f"  solver, {ARGS.order_s:4.1f} s limit   {short.travel_s:8.2f} s "
        f"({100 * short.improvement:.1f} % shorter), {short.elapsed_s:.2f} s wall, "
        f"{short.checked_steps} steps checked, {sum(1 for v in short.via if v)} moves through "
        f"via poses, colliding moves without a detour {list(short.colliding_moves)}"
    )
    print(
        f"  solver, {4 * ARGS.order_s:4.1f} s limit   {long.travel_s:8.2f} s "
        f"(the shorter limit's order is {100 * (short.travel_s / long.travel_s - 1):+.2f} % "
        "against it)"
    )


if __name__ == "__main__":
    main()
