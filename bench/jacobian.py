"""Speed and memory of the stacked error-propagation matrix E (issue 2).

Seed robot, position kind, the identifiable parameters; prints poses/s (median of repeats) for
N = 10,000 and the peak memory (tracemalloc, which numpy reports its buffers to) for several N
to show that memory grows linearly. Target: >= 500,000 poses/s (10,000 poses in <= 20 ms).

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
from core.robot import load_example  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    model = load_example("seed")
    rng = np.random.default_rng(0)
    limits = model.joint_limits_deg()
    q_all = rng.uniform(limits[:, 0], limits[:, 1], (100_000, model.n_joints))
    ep = error_propagation(model, q_all[:2000], "position")
    names = identify(ep.E, ep.parameters).identifiable
    print(f"seed robot, position kind, L = {len(names)} identifiable parameters")

    n = 10_000
    q = q_all[:n]
    error_propagation(model, q, "position", names)  # warm-up
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        error_propagation(model, q, "position", names)
        times.append(time.perf_counter() - t0)
    med, best = float(np.median(times)), float(np.min(times))
    print(
        f"N = {n}: median {med * 1e3:.2f} ms ({n / med:,.0f} poses/s), "
        f"best {best * 1e3:.2f} ms ({n / best:,.0f} poses/s) over {args.repeats} runs"
    )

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
