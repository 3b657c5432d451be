"""Estimation speed and statistical efficiency (issue 4).

1. Time to converge: seed robot (nominal → Table 1 "real"), 120 single-coordinate jig
   measurements (x, y, z cycling) at random poses, noise 0.02 mm, default parameter set
   (the 27 identifiable ones); median wall time of the fit (``calibrate(..., assess=False)``)
   over repeats (each a fresh noise draw). Target ≤ 0.2 s. Also shown: the same with the
   verdict and misconfiguration detectors (``assess=True``, the default), 120 tracker
   positions, and robust (Huber) fits.
2. Monte-Carlo efficiency: the same 120 poses, ``--draws`` noise draws (≥ 200); per draw the
   mean squared TCP position error of the calibrated model against the real robot over 500
   fresh poses; efficiency = mean over draws / Cramér–Rao prediction² (CONVENTIONS.md, E at the
   real robot for the identified set). An efficient estimator gives 1; target ≤ 1.1.

3. Model selection (issue 12): FIGAROH's synthetic UR10 case — TCP at the last axis' flange
   (tool = identity), 50 random positions, σ 0.1 mm — RMS TCP error against the real robot on
   500 fresh poses, for the default (BIC-guided growth), the 25 parameters identifiable at
   nominal, the earlier rank-only growth (27: j5.a, j5.alpha) and BIC with drops; per seed and
   the default over the best of the two fixed sets (target ≤ 1.05).

    python3 bench/estimation.py [--repeats 15] [--draws 200] [--seeds 8]

``calibrate`` runs BLAS single-threaded (``core.blas``): its matrices are small (≤ 360 × 42),
and OpenBLAS threads only contend, badly so on a loaded 2-core machine (10–40× slower measured
here before that).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.estimation import calibrate  # noqa: E402
from core.jacobian import error_propagation, pose_jacobian  # noqa: E402
from core.kinematics import tcp_positions  # noqa: E402
from core.measurements import Noise  # noqa: E402
from core.observability import predicted_rms_mm  # noqa: E402
from core.robot import Frame, load_example  # noqa: E402
from core.simulation import simulate_measurements  # noqa: E402


def _timing(nominal, real, q, kinds, noise, repeats, robust="none", label="", assess=False):
    times, iters, n_params = [], [], 0
    for k in range(repeats):
        ms = simulate_measurements(real, q, kinds, noise, seed=10_000 + k)
        start = time.perf_counter()
        res = calibrate(nominal, ms, noise=noise, robust=robust, assess=assess)
        times.append(time.perf_counter() - start)
        iters.append(res.iterations)
        n_params = len(res.parameters)
        if not res.converged:
            print(f"  warning: run {k} did not converge: {res.message}")
    t = np.array(times)
    print(
        f"{label:<44} L = {n_params:2d}  median {np.median(t) * 1e3:7.1f} ms  "
        f"(min {t.min() * 1e3:6.1f}, max {t.max() * 1e3:6.1f})  "
        f"Jacobian evaluations median {int(np.median(iters))}"
    )
    return float(np.median(t))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--draws", type=int, default=200)
    parser.add_argument("--seeds", type=int, default=8)
    args = parser.parse_args()
    nominal, real = load_example("seed", "nominal"), load_example("seed", "real")
    noise = Noise(position_mm=0.02, orientation_deg=0.01)
    limits = nominal.joint_limits_deg()
    rng = np.random.default_rng(0)
    q = rng.uniform(limits[:, 0], limits[:, 1], (120, 6))
    jig = np.array(["x", "y", "z"] * 40)
    q_eval = rng.uniform(limits[:, 0], limits[:, 1], (500, 6))

    print("== time to converge (seed robot, noise 0.02 mm) ==")
    calibrate(nominal, simulate_measurements(real, q, jig, noise, seed=1), noise=noise)  # warm
    median = _timing(
        nominal, real, q, jig, noise, args.repeats, label="120 jig measurements (x/y/z), plain"
    )
    _timing(nominal, real, q, "position", noise, args.repeats, label="120 tracker positions, plain")
    _timing(nominal, real, q, jig, noise, max(3, args.repeats // 3), "huber", "120 jig, huber")
    _timing(
        nominal,
        real,
        q,
        jig,
        noise,
        args.repeats,
        label="120 jig, plain, with assessment",
        assess=True,
    )
    print(f"target <= 200 ms: {'met' if median <= 0.2 else 'NOT met'} ({median * 1e3:.1f} ms)")

    print(f"\n== Monte-Carlo efficiency ({args.draws} noise draws, 500 evaluation poses) ==")
    p_real = tcp_positions(real, q_eval)
    mse, names = [], None
    start = time.perf_counter()
    for k in range(args.draws):
        ms = simulate_measurements(real, q, jig, noise, seed=20_000 + k)
        res = calibrate(nominal, ms, noise=noise, assess=False)
        if names is None:
            names = res.parameters
        elif res.parameters != names:
            print(f"  note: draw {k} identified a different set ({len(res.parameters)} names)")
        d = tcp_positions(res.model, q_eval) - p_real
        mse.append(float(np.mean(np.sum(d**2, axis=1))))
    elapsed = time.perf_counter() - start
    e_w = error_propagation(real, q, jig, list(names), noise).E
    j_eval, _ = pose_jacobian(real, q_eval, list(names), orientation=False)
    pred = predicted_rms_mm(e_w, j_eval)
    mse_arr = np.array(mse)
    eff = float(mse_arr.mean() / pred**2)
    se = float(mse_arr.std(ddof=1) / math.sqrt(len(mse_arr)) / pred**2)
    print(f"parameters L = {len(names)}; Cramér–Rao RMS prediction {pred * 1e3:.2f} µm")
    print(
        f"RMS TCP error over draws {math.sqrt(mse_arr.mean()) * 1e3:.2f} µm; "
        f"efficiency mean(MSE) / CR² = {eff:.3f} ± {1.96 * se:.3f} (95 % CI)"
    )
    print(f"target <= 1.1: {'met' if eff <= 1.1 else 'NOT met'}  ({elapsed:.1f} s for the draws)")
    _model_selection(args.seeds)


def _model_selection(seeds: int) -> None:
    print("\n== model selection: UR10, TCP on the last axis, 50 positions, σ 0.1 mm ==")
    nominal = replace(load_example("ur10", "nominal"), tool=Frame())
    real = replace(load_example("ur10", "real"), tool=Frame())
    noise = Noise(position_mm=0.1)
    lim = nominal.joint_limits_deg()
    print("seed  default (L, conv, mm)   fixed 25   rank-grown 27 (conv)   BIC+drop (L)   ratio")
    worst = 0.0
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        q = rng.uniform(lim[:, 0], lim[:, 1], (50, 6))
        q_val = rng.uniform(lim[:, 0], lim[:, 1], (500, 6))
        ms = simulate_measurements(real, q, "position", noise, seed=100 + seed)
        p_real = tcp_positions(real, q_val)

        def err(model, q_val=q_val, p_real=p_real):
            d = tcp_positions(model, q_val) - p_real
            return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))

        default = calibrate(nominal, ms, noise=noise)
        start = list(default.selection.trials[0].changed)
        fixed = calibrate(nominal, ms, parameters=start, noise=noise)
        rank = calibrate(nominal, ms, noise=noise, criterion="rank")
        drop = calibrate(nominal, ms, noise=noise, drop=True)
        best = min(err(fixed.model), err(rank.model))
        ratio = err(default.model) / best
        worst = max(worst, ratio)
        print(
            f"{seed:4d}  {len(default.parameters):2d} {str(default.converged):5s} "
            f"{err(default.model):.4f}      {err(fixed.model):.4f}     "
            f"{err(rank.model):.4f} ({len(rank.parameters)}, {rank.converged})        "
            f"{err(drop.model):.4f} ({len(drop.parameters)})   {ratio:.3f}"
        )
    print(
        f"worst default / best fixed set = {worst:.3f}; target <= 1.05: "
        f"{'met' if worst <= 1.05 else 'NOT met'}"
    )


if __name__ == "__main__":
    main()
