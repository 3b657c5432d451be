"""``observa simulate``: fill in a measuring plan with what a simulated "real" robot measures,
offline (core.simulation), so that the whole job can be tried without a robot::

    observa simulate --plan plan.csv --out measured.csv --noise-mm 0.02 --gross 1

The plan is any measurement CSV (``GET /v1/selections/{id}/plan.csv``; its value cells are
ignored); the output is the same rows with the values filled in, ready for
``POST /v1/calibrations/csv``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

DESCRIPTION = (
    "Fill in a measuring plan (e.g. GET /v1/selections/{id}/plan.csv) with what a simulated"
    " 'real' robot measures there, with noise and optional gross errors: the file"
    " POST /v1/calibrations/csv takes. Offline; for trying the whole job without a robot."
)
#: Defaults a careful first try uses: a laser-tracker-like σ and a seeded draw.
DEFAULT_NOISE_MM = 0.02
DEFAULT_NOISE_DEG = 0.01
DEFAULT_GROSS_MM = 2.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``observa simulate``."""
    parser.add_argument(
        "--robot",
        default="seed",
        help="the nominal robot: an example name (seed, puma560, ur10) or a Robot JSON file",
    )
    truth = parser.add_mutually_exclusive_group()
    truth.add_argument(
        "--real",
        default=None,
        help="the 'real' robot: an example name (its 'real' variant) or a Robot JSON file "
        "(default: the example's 'real' variant; a JSON --robot needs --real or --perturb-mm)",
    )
    truth.add_argument(
        "--perturb-mm",
        type=float,
        default=None,
        help="draw the 'real' robot: σ of every length shift, mm (with --perturb-deg)",
    )
    parser.add_argument(
        "--perturb-deg", type=float, default=0.05, help="σ of every angle shift, degrees"
    )
    parser.add_argument("--perturb-seed", type=int, default=0, help="seed of that draw")
    parser.add_argument("--plan", required=True, help="the measuring plan CSV to fill in")
    parser.add_argument("--out", default="-", help="output CSV file ('-': standard output)")
    parser.add_argument("--real-out", default=None, help="also write the 'real' robot (JSON)")
    parser.add_argument(
        "--noise-mm", type=float, default=DEFAULT_NOISE_MM, help="σ of a position coordinate, mm"
    )
    parser.add_argument(
        "--noise-deg", type=float, default=DEFAULT_NOISE_DEG, help="σ of an orientation, degrees"
    )
    parser.add_argument("--gross", type=int, default=0, help="measurements given a gross error")
    parser.add_argument(
        "--gross-mm", type=float, default=DEFAULT_GROSS_MM, help="size of a gross error, mm"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise and gross errors")


def _robot(spec: str, variant: str) -> object:
    from core.robot import RobotModel, example_names, load_example

    if spec in example_names():
        return load_example(spec, variant)
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"{spec!r} is neither an example robot {example_names()} nor a file")
    return RobotModel.from_dict(json.loads(path.read_text(encoding="utf-8")))


def run(args: argparse.Namespace) -> int:
    """Fill in the plan; exit code (2 with a one-line message on bad input)."""
    import numpy as np

    from core.measurement_io import format_measurements_csv, parse_plan_csv
    from core.measurements import Noise
    from core.robot import example_names
    from core.simulation import Perturbation, perturbed_robot, simulate

    try:
        nominal = _robot(args.robot, "nominal")
        if args.perturb_mm is not None:
            real = perturbed_robot(
                nominal, Perturbation(args.perturb_mm, args.perturb_deg, args.perturb_seed)
            )
        elif args.real is not None:
            real = _robot(args.real, "real")
        elif args.robot in example_names():
            real = _robot(args.robot, "real")
        else:
            raise ValueError("--robot is a file: give the 'real' robot (--real or --perturb-mm)")
        plan = parse_plan_csv(Path(args.plan).read_text(encoding="utf-8"))
        if args.gross < 0 or args.gross > len(plan.ids):
            raise ValueError(f"--gross: expected 0..{len(plan.ids)} (the plan's rows)")
        sim = simulate(
            real,
            plan.q_deg,
            plan.kinds,
            noise=Noise(position_mm=args.noise_mm, orientation_deg=args.noise_deg),
            seed=args.seed,
            outlier_fraction=args.gross / len(plan.ids),
            outlier_mm=args.gross_mm if args.gross else 0.0,
            # a plan's payload_kg column: each row measured under its payload (deflection of a
            # compliant robot, and the column carried into the output for the calibration)
            payload_kg=plan.payload_kg if np.any(plan.payload_kg > 0) else None,
        )
        text = format_measurements_csv(sim.measurements, ids=plan.ids)
        if args.out == "-":
            sys.stdout.write(text)
        else:
            Path(args.out).write_text(text, encoding="utf-8")
        if args.real_out:
            Path(args.real_out).write_text(json.dumps(real.to_dict(), indent=2), encoding="utf-8")
    except (ValueError, OSError) as exc:  # input errors of core are ValueErrors
        print(f"observa simulate: {exc}", file=sys.stderr)
        return 2
    gross = [plan.ids[i] for i in np.flatnonzero(sim.gross)]
    print(
        f"observa simulate: {len(plan.ids)} measurements of {real.name!r}"
        + (f", gross errors at {', '.join(gross)}" if gross else "")
        + ("" if args.out == "-" else f" → {args.out}"),
        file=sys.stderr,
    )
    return 0
