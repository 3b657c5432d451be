"""Measuring order (core.measuring_order): time and joint travel against the selection's order,
for selections of the sizes a cell measures.

    python3 bench/measuring_order.py
"""

from __future__ import annotations

import time

import numpy as np

from core.candidates import generate_candidates
from core.measuring_order import MAX_LOCAL_SEARCH_POSES, measuring_order
from core.robot import load_example


def main() -> None:
    robot = load_example("seed")
    pool = generate_candidates(robot, 2000, "xyz", seed=1)
    q_all = np.asarray(pool.q_deg)
    rng = np.random.default_rng(0)
    print(f"local search up to {MAX_LOCAL_SEARCH_POSES} poses, cheapest-arc path above")
    print("   poses  time (s)  travel (deg)  given order (deg)  ratio")
    for n in (30, 60, 80, 120, 300):
        q = q_all[rng.choice(len(q_all), n, replace=False)]
        t0 = time.perf_counter()
        result = measuring_order(q)
        elapsed = time.perf_counter() - t0
        print(
            f"{n:8d}  {elapsed:8.3f}  {result.travel_deg:12.0f}  {result.given_travel_deg:17.0f}"
            f"  {result.travel_deg / result.given_travel_deg:5.2f}"
        )


if __name__ == "__main__":
    main()
