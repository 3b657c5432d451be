"""Benchmark of task-space (I) selection (issue 13): work-region accuracy against D and random.

Run from the repository root (or through ``python3 bench/selection.py --criterion-i``)::

    python3 bench/selection_i.py            # seed and PUMA-like, N = 1,000 / 10,000, M = 30 / 60
    python3 bench/selection_i.py --quick    # N = 1,000 only

For each robot, N quasi-random position candidates (:mod:`core.candidates`) and M, the work
region is a TCP box centred on the median candidate TCP with half-width 10 % of the reach
(the largest candidate TCP distance from the base origin), filled with up to ``--work`` poses
within the joint limits; noise 0.02 mm. Printed per row: the predicted RMS TCP error over the
work poses (Cramér–Rao, mm) of the I ``auto`` selection, of the D ``auto`` selection
(:func:`core.selection.select_poses`) and the median of ``--draws`` random subsets; the I
selection's gain over D; I seconds (wall and CPU of this process: the machine is shared); the
certified lower bound on the RMS of any selection (first-order relaxation) with its seconds, and
the efficiency ``bound / I`` (RMS ratio, ≤ 1). Then the fewest poses that reach the D selection's
figure, with the certified floor on that count.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

if __name__ == "__main__":
    _ARGS = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    _ARGS.add_argument("--quick", action="store_true", help="N = 1,000 only")
    _ARGS.add_argument("--robots", default="seed,puma560")
    _ARGS.add_argument("--n", default="1000,10000")
    _ARGS.add_argument("--m", default="30,60")
    _ARGS.add_argument("--work", type=int, default=200, help="work poses in the box")
    _ARGS.add_argument("--draws", type=int, default=1000)
    _ARGS.add_argument("--seed", type=int, default=0)
    _ARGS.add_argument("--threads", type=int, default=1)
    _ARGS.add_argument("--no-fewest", action="store_true", help="skip the fewest-poses rows")
    ARGS = _ARGS.parse_args()
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, str(ARGS.threads))
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from core.candidates import generate_candidates  # noqa: E402
from core.fewest_poses import fewest_poses  # noqa: E402
from core.i_bound import relaxation_bound  # noqa: E402
from core.i_optimal import select_i  # noqa: E402
from core.measurements import Noise  # noqa: E402
from core.robot import load_example  # noqa: E402
from core.selection import select_poses  # noqa: E402
from core.task_space import information_blocks, work_poses_in_box, work_region  # noqa: E402

NOISE = Noise(position_mm=0.02, orientation_deg=0.01)
#: Half-width of the work box as a fraction of the reach.
WORK_HALF_WIDTH = 0.10


def random_variances(U, W, count, draws, rng) -> np.ndarray:
    """tr(W X_S⁻¹) of ``draws`` random subsets of ``count`` candidates (batched solves)."""
    N, r, L = U.shape
    out = np.empty(draws)
    for lo in range(0, draws, 100):
        k = min(100, draws - lo)
        idx = np.array([rng.choice(N, count, replace=False) for _ in range(k)])
        rows = U[idx].reshape(k, count * r, L)
        X = np.matmul(rows.transpose(0, 2, 1), rows)
        out[lo : lo + k] = np.einsum("ij,kji->k", W, np.linalg.inv(X))
    return out


def rms(U, W, sel) -> float:
    rows = U[sel].reshape(-1, U.shape[2])
    return math.sqrt(float(np.trace(W @ np.linalg.inv(rows.T @ rows))))


def timed(fn, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - wall, time.process_time() - cpu


def run(args, checks: list[str]) -> None:
    ns = [1000] if args.quick else [int(v) for v in args.n.split(",")]
    ms = [int(v) for v in args.m.split(",")]
    print(f"\n# criterion I (BLAS threads {args.threads}, load {os.getloadavg()[0]:.1f})")
    header = (
        f"{'robot':8} {'N':>6} {'M':>3} {'P':>4} {'I rms':>8} {'D rms':>8} {'rand med':>8} "
        f"{'I vs D':>7} {'I wall':>7} {'I cpu':>6} {'bound':>8} {'b wall':>7} {'b cpu':>6} "
        f"{'eff':>6}"
    )
    print(header)
    print("-" * len(header))
    fewest_rows = []
    for robot in args.robots.split(","):
        model = load_example(robot)
        for n in ns:
            cand = generate_candidates(model, n, "position", seed=args.seed)
            blk = information_blocks(model, cand.q_deg, cand.kinds, None, NOISE)
            U = blk.U
            reach = float(np.linalg.norm(cand.tcp_mm, axis=1).max())
            centre = np.median(cand.tcp_mm, axis=0)
            half = WORK_HALF_WIDTH * reach
            qw = work_poses_in_box(model, centre - half, centre + half, args.work, seed=1)
            W = work_region(model, qw, blk.parameters).W
            for m in ms:
                res_i, i_wall, i_cpu = timed(select_i, U, W, m, seed=args.seed)
                b, b_wall, b_cpu = timed(relaxation_bound, U, m, W=W)
                res_d = select_poses(model, cand.q_deg, cand.kinds, m, noise=NOISE, seed=args.seed)
                rv = random_variances(U, W, m, args.draws, np.random.default_rng(args.seed + 1))
                i_rms = math.sqrt(res_i.variance_mm2)
                d_rms = rms(U, W, res_d.selected)
                gain = 1.0 - i_rms / d_rms
                eff = b.rms_lower_mm / i_rms
                print(
                    f"{robot:8} {n:6d} {m:3d} {qw.shape[0]:4d} {i_rms:8.5f} {d_rms:8.5f} "
                    f"{math.sqrt(float(np.median(rv))):8.5f} {100 * gain:6.1f}% {i_wall:7.2f} "
                    f"{i_cpu:6.2f} {b.rms_lower_mm:8.5f} {b_wall:7.2f} {b_cpu:6.2f} {eff:6.4f}"
                )
                checks.append(
                    f"target I >= 10 % below D ({robot}, N={n}, M={m}): {100 * gain:.1f} % -> "
                    f"{'met' if gain >= 0.10 else 'MISSED'}"
                )
                if n == 10000 and m == 60:
                    checks.append(
                        f"target I auto within 2 s ({robot}, N=10000, M=60): {i_wall:.2f} s wall, "
                        f"{i_cpu:.2f} s CPU -> {'met' if i_wall <= 2 else 'MISSED'}"
                        f"{' (CPU met)' if i_wall > 2 and i_cpu <= 2 else ''}"
                    )
                if n == 10000:
                    checks.append(
                        f"target bound within 10 s ({robot}, N=10000, M={m}): {b_wall:.2f} s "
                        f"wall ({b.status}) -> {'met' if b_wall <= 10 else 'MISSED'}"
                    )
                if not args.no_fewest:
                    few, f_wall, _ = timed(fewest_poses, U, W, d_rms)
                    fewest_rows.append((robot, n, m, d_rms, few, f_wall))
    if fewest_rows:
        print("\n# fewest poses reaching the D selection's work-region RMS (I auto per count)")
        print(f"{'robot':8} {'N':>6} {'D M':>4} {'target':>8} {'count':>5} {'floor':>5} {'s':>6}")
        for robot, n, m, target, few, secs in fewest_rows:
            print(
                f"{robot:8} {n:6d} {m:4d} {target:8.5f} {few.count:5d} {few.count_lower:5d} "
                f"{secs:6.2f}"
            )
            ok = few.count <= math.floor(1.1 * few.count_lower)
            checks.append(
                f"target fewest count <= floor + 10 % ({robot}, N={n}, D M={m}): {few.count} vs "
                f"floor {few.count_lower} -> {'met' if ok else 'MISSED'}"
            )


if __name__ == "__main__":
    lines: list[str] = []
    run(ARGS, lines)
    print()
    for line in lines:
        print(line)
