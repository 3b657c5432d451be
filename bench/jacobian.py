"""Speed and memory of the stacked error-propagation matrix E (issues 2 and 11).

Seed robot, position kind, the identifiable parameters; prints poses/s (median of repeats) for
N = 10,000 and the peak memory (tracemalloc, which numpy reports its buffers to) for several N
to show that memory grows linearly. Target: >= 500,000 poses/s (10,000 poses in <= 20 ms).
Then a 7-DoF arm two ways, the iiwa14 as its standard-DH table and as its URDF (issue 11:
the URDF row within 1.5x of the DH row).

    python3 bench/jacobian.py [--repeats 30]
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.identifiability import identify  # noqa: E402
from core.jacobian import error_propagation  # noqa: E402
from core.robot import Joint, RobotModel, load_example  # noqa: E402

N_POSES = 10_000


def iiwa14_dh() -> RobotModel:
    """The iiwa14 as its published standard-DH table (d1, d3, d5, d7 = 360, 420, 400, 126 mm)."""
    d = (360.0, 0.0, 420.0, 0.0, 400.0, 0.0, 126.0)
    alpha = (-90.0, 90.0, 90.0, -90.0, -90.0, 90.0, 0.0)
    limits = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)
    joints = tuple(
        Joint(d=di, alpha=ai, min=-li, max=li) for di, ai, li in zip(d, alpha, limits, strict=True)
    )
    return RobotModel("iiwa14-dh", "dh", joints)


def speed(model: RobotModel, label: str, repeats: int, q_all: np.ndarray) -> float:
    """Print and return the median poses/s of E over N_POSES poses (identifiable columns)."""
    ep = error_propagation(model, q_all[:2000], "position")
    names = identify(ep.E, ep.parameters).identifiable
    q = q_all[:N_POSES]
    error_propagation(model, q, "position", names)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        error_propagation(model, q, "position", names)
        times.append(time.perf_counter() - t0)
    med, best = float(np.median(times)), float(np.min(times))
    print(
        f"{label:<22} L = {len(names):>2}  N = {N_POSES}: median {med * 1e3:6.2f} ms "
        f"({N_POSES / med:>9,.0f} poses/s), best {best * 1e3:6.2f} ms "
        f"({N_POSES / best:>9,.0f} poses/s) over {repeats} runs"
    )
    return N_POSES / med


def readings(model: RobotModel, n: int) -> np.ndarray:
    limits = model.joint_limits_deg()
    return np.random.default_rng(0).uniform(limits[:, 0], limits[:, 1], (n, model.n_joints))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    model = load_example("seed")
    q_all = readings(model, 100_000)
    print("position kind, the identifiable parameters (L)")
    speed(model, "seed (dh_hayati, 6R)", args.repeats, q_all)
    arm_dh, arm_urdf = iiwa14_dh(), load_example("iiwa14")
    q7 = readings(arm_urdf, N_POSES)
    dh_rate = speed(arm_dh, "iiwa14 as DH (7R)", args.repeats, q7)
    urdf_rate = speed(arm_urdf, "iiwa14 as URDF (7R)", args.repeats, q7)
    print(f"URDF / DH poses/s: {urdf_rate / dh_rate:.2f} (target >= 1/1.5 = 0.67)")
    ep = error_propagation(model, q_all[:2000], "position")
    names = identify(ep.E, ep.parameters).identifiable

    print("peak memory (tracemalloc) while building E:")
    for size in (1_000, 10_000, 100_000):
        tracemalloc.start()
        ep = error_propagation(model, q_all[:size], "position", names)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        e_bytes = ep.E.nbytes
        print(
            f"  N = {size:>7,}: peak {peak / 2**20:8.2f} MiB = {peak / size:7.0f} B/pose "
            f"(E itself {e_bytes / 2**20:.2f} MiB)"
        )


if __name__ == "__main__":
    main()
