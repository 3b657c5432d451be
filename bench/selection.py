"""Benchmark of pose selection (issue 3): methods against the certified bound and random subsets.

Run from the repository root::

    python3 bench/selection.py            # the full table (a few minutes)
    python3 bench/selection.py --quick    # N = 1,000 only
    python3 bench/selection.py --criterion-i --methods auto   # + the task-space (I) rows

For each robot, measurement kind (``position``: 3 rows per pose; ``xyz``: one coordinate per
pose, cycling x, y, z — the seed's jig), N candidates (quasi-random, :mod:`core.candidates`) and
M, it prints every method's logdet, O1, D-efficiency against the bound B of ``auto`` (the
first-order relaxation, :mod:`core.relaxation`) and seconds (wall clock of ``select_poses``
including the set-up of E and the identifiability; greedy and exchange: the median of
``--repeat`` runs), then the median and best of
``--draws`` random subsets of M candidates. BLAS runs single-threaded unless ``--threads`` is
given (:func:`core.blas.limit_blas_threads`, the service workers' policy): on 2 shared cores
the multi-threaded BLAS was 2–4× slower for these small products.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

_ARGS = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
_ARGS.add_argument("--quick", action="store_true", help="N = 1,000 only")
_ARGS.add_argument("--robots", default="seed,puma560")
_ARGS.add_argument("--n", default="1000,10000", help="candidate counts")
_ARGS.add_argument("--m", default="30,60", help="selection sizes")
_ARGS.add_argument("--kinds", default="position,xyz")
_ARGS.add_argument("--methods", default="greedy,exchange,relaxation,auto")
_ARGS.add_argument("--draws", type=int, default=1000, help="random subsets per case")
_ARGS.add_argument("--seed", type=int, default=0)
_ARGS.add_argument("--threads", type=int, default=1, help="BLAS threads")
_ARGS.add_argument("--criteria", action="store_true", help="also run E and A at N = 1,000")
_ARGS.add_argument("--repeat", type=int, default=3, help="runs of greedy/exchange (median s)")
_ARGS.add_argument(
    "--progress",
    action="store_true",
    help="also time greedy/exchange with a progress callback (runs interleaved: method+cb rows)",
)
_ARGS.add_argument(
    "--criterion-i", action="store_true", help="also the task-space (I) rows (bench/selection_i.py)"
)
ARGS = _ARGS.parse_args()
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from core.blas import limit_blas_threads  # noqa: E402

limit_blas_threads(ARGS.threads)  # the process's BLAS policy, as the service's workers set it

import numpy as np  # noqa: E402

from core.candidates import generate_candidates  # noqa: E402
from core.observability import d_efficiency  # noqa: E402
from core.robot import load_example  # noqa: E402
from core.selection import pose_blocks, select_poses  # noqa: E402


def blocks(model, q, kinds, parameters) -> np.ndarray:
    """Per-candidate rows U (N, r, L) of E (zero-padded), as core.selection builds them."""
    return pose_blocks(model, q, kinds, list(parameters)).U


def random_logdets(U: np.ndarray, count: int, draws: int, rng: np.random.Generator) -> np.ndarray:
    N, r, L = U.shape
    out = np.empty(draws)
    for lo in range(0, draws, 100):
        k = min(100, draws - lo)
        idx = np.array([rng.choice(N, count, replace=False) for _ in range(k)])
        rows = U[idx].reshape(k, count * r, L)
        sign, ld = np.linalg.slogdet(np.matmul(rows.transpose(0, 2, 1), rows))
        out[lo : lo + k] = np.where(sign > 0, ld, -np.inf)
    return out


def o1_of(logdet: float, L: int, count: int) -> float:
    return math.exp(logdet / (2 * L)) / math.sqrt(count) if math.isfinite(logdet) else 0.0


def main() -> None:
    ns = [1000] if ARGS.quick else [int(v) for v in ARGS.n.split(",")]
    ms = [int(v) for v in ARGS.m.split(",")]
    methods = ARGS.methods.split(",")
    header = (
        f"{'robot':8} {'kinds':8} {'N':>6} {'M':>3} {'L':>3} {'method':12} {'logdet':>10} "
        f"{'O1':>8} {'D-eff':>7} {'seconds':>8}  notes"
    )
    print(f"# bench/selection.py  (BLAS threads {ARGS.threads}, load {os.getloadavg()[0]:.1f})")
    print(header)
    print("-" * len(header))
    checks: list[str] = []
    for robot in ARGS.robots.split(","):
        model = load_example(robot)
        for kinds in ARGS.kinds.split(","):
            for n in ns:
                cand = generate_candidates(model, n, kinds, seed=ARGS.seed)
                for m in ms:
                    run_case(model, robot, kinds, cand, n, m, methods, checks)
    if ARGS.criteria:
        run_criteria()
    if ARGS.criterion_i:
        import selection_i  # bench/selection_i.py, beside this script

        i_args = argparse.Namespace(
            quick=ARGS.quick,
            robots=ARGS.robots,
            n=ARGS.n,
            m=ARGS.m,
            work=200,
            draws=ARGS.draws,
            seed=ARGS.seed,
            threads=ARGS.threads,
            no_fewest=False,
        )
        selection_i.run(i_args, checks)
    print()
    for line in checks:
        print(line)


#: Seconds spent in the progress machinery (Reporter.emit and .offer: the exact criterion of
#: the incumbent, the callback, the copies), summed by the wrappers :func:`_timed` installs.
SPENT = {"s": 0.0}


def _timed(fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            SPENT["s"] += time.perf_counter() - t

    return wrapper


if ARGS.progress:
    import core.progress  # noqa: E402

    core.progress.Reporter.emit = _timed(core.progress.Reporter.emit)
    core.progress.Reporter.offer = _timed(core.progress.Reporter.offer)


def run_case(model, robot, kinds, cand, n, m, methods, checks) -> None:
    results = {}
    for method in methods:
        times: list[float] = []
        times_cb: list[float] = []
        cpu: dict[bool, list[float]] = {False: [], True: []}  # CPU s: robust to other load
        reports: list[object] = []
        spent: list[float] = []
        timed = method in ("greedy", "exchange")
        for _ in range(ARGS.repeat if timed else 1):
            # with --progress, runs without and with a callback alternate (same load for both)
            SPENT["s"] = 0.0
            for cb in (None, reports.append) if ARGS.progress and timed else (None,):
                t, c = time.perf_counter(), time.process_time()
                res = select_poses(
                    model, cand.q_deg, cand.kinds, m, method=method, seed=ARGS.seed, progress=cb
                )
                (times if cb is None else times_cb).append(time.perf_counter() - t)
                cpu[cb is not None].append(time.process_time() - c)
                if cb is not None:
                    spent.append(SPENT["s"])
                if cb is not None:
                    res_cb = res
        results[method] = (res, float(np.median(times)))
        if times_cb:
            same = res_cb.selected.tolist() == res.selected.tolist()
            results[f"{method}+cb"] = (res_cb, float(np.median(times_cb)))
            c0, c1 = float(np.median(cpu[False])), float(np.median(cpu[True]))
            checks.append(
                f"progress callback overhead ({robot}, {kinds}, N={n}, M={m}, {method}): median "
                f"CPU {c0:.3f} s -> {c1:.3f} s ({c1 / c0 - 1.0:+.1%}; wall {np.median(times):.3f}"
                f" -> {np.median(times_cb):.3f} s), {len(reports) / len(times_cb):.1f} reports "
                f"per run, {np.median(spent) * 1e3:.2f} ms in the progress code "
                f"({np.median(spent) / c1:.2%}), same selection: {same}"
            )
    ref = next((results[k][0] for k in ("auto", "relaxation") if k in results), None)
    bound = ref.bound if ref is not None else None
    L = len(next(iter(results.values()))[0].parameters)
    B = bound.logdet_upper if bound is not None else math.nan
    for method, (res, secs) in results.items():
        eff = d_efficiency(res.logdet, B, L) if bound is not None else math.nan
        note = f"swaps {res.iterations}"
        if method == "auto":
            note += f", restarts {res.restarts}, greedy {res.greedy_logdet:.3f}"
        if res.bound is not None:
            b = res.bound
            note += f"; B {b.logdet_upper:.3f} ({b.method}, gap {b.gap:.1e}, {b.elapsed_s:.2f} s)"
        print(
            f"{robot:8} {kinds:8} {n:6d} {m:3d} {L:3d} {method:12} {res.logdet:10.3f} "
            f"{res.indices.O1:8.4f} {eff:7.4f} {secs:8.3f}  {note}"
        )
        if method == "exchange" and n == 10000 and m == 60 and kinds == "position":
            checks.append(
                f"target greedy+exchange <= 0.5 s at N=10000, M=60 ({robot}, position, L={L}): "
                f"{secs:.3f} s -> {'met' if secs <= 0.5 else 'MISSED'}"
            )
    if bound is not None:
        ok_b = bound.elapsed_s <= 10.0
        if n == 10000:
            checks.append(
                f"target bound within 10 s at N=10000 ({robot}, {kinds}, M={m}): "
                f"{bound.elapsed_s:.2f} s -> {'met' if ok_b else 'MISSED'}"
            )
        if kinds == "position" and m == 60 and "auto" in results:
            eff = d_efficiency(results["auto"][0].logdet, B, L)
            checks.append(
                f"target D-eff >= 0.995 ({robot}, position, N={n}, M=60): auto {eff:.4f} -> "
                f"{'met' if eff >= 0.995 else 'MISSED'}"
            )
        if "exchange" in results and "auto" in results:
            d = results["auto"][0].logdet - results["exchange"][0].logdet
            checks.append(
                f"auto over plain exchange ({robot}, {kinds}, N={n}, M={m}): +{d:.3f} logdet, "
                f"D-eff {d_efficiency(results['exchange'][0].logdet, B, L):.4f} -> "
                f"{d_efficiency(results['auto'][0].logdet, B, L):.4f}"
            )
    res0 = next(iter(results.values()))[0]
    U = blocks(model, cand.q_deg, cand.kinds, res0.parameters)
    t = time.perf_counter()
    lds = random_logdets(U, m, ARGS.draws, np.random.default_rng(ARGS.seed + 1))
    secs = time.perf_counter() - t
    for label, v in (("random med", float(np.median(lds))), ("random best", float(lds.max()))):
        eff = d_efficiency(v, B, L) if bound is not None else math.nan
        print(
            f"{robot:8} {kinds:8} {n:6d} {m:3d} {L:3d} {label:12} {v:10.3f} "
            f"{o1_of(v, L, m):8.4f} {eff:7.4f} {secs:8.3f}  of {ARGS.draws} draws"
        )
    best = max(r[0].indices.O1 for r in results.values())
    checks.append(
        f"O1 selected / median random ({robot}, {kinds}, N={n}, M={m}): "
        f"{best:.4f} / {o1_of(float(np.median(lds)), L, m):.4f} = "
        f"{best / o1_of(float(np.median(lds)), L, m):.3f}"
    )
    print()


def run_criteria() -> None:
    model = load_example("seed")
    cand = generate_candidates(model, 1000, "position", seed=ARGS.seed)
    print("\n# E and A criteria, seed robot, position, N = 1000, M = 30")
    for criterion in ("D", "E", "A"):
        t = time.perf_counter()
        res = select_poses(model, cand.q_deg, cand.kinds, 30, criterion=criterion, seed=ARGS.seed)
        b = res.bound
        extra = ""
        if b is not None and b.criterion_bound is not None:
            extra = f"bound {b.criterion_bound:.4g}, efficiency {b.criterion_efficiency:.4f}"
        print(
            f"{criterion}: value {res.criterion_value:.5g}  logdet {res.logdet:.3f}  "
            f"O3 {res.indices.O3:.4g}  O5 {res.indices.O5:.4g}  {time.perf_counter() - t:.2f} s  "
            f"{extra}"
        )


if __name__ == "__main__":
    main()
