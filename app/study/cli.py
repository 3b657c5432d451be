"""``observa study`` / ``python3 -m app.study``: options, robots by name, file or store, output."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from app.study.design import ESTIMATORS, StudyConfig
from app.study.experiment import run_study
from app.study.outputs import write_outputs
from core.errors import InputError
from core.robot import RobotModel, example_names, load_example
from core.selection import SelectionError

#: ``--help``'s first line.
DESCRIPTION = "The seed's study, reproduced: O1 against the error left after calibration."

#: ``--robot stored:<id>`` / ``--real stored:<id>``: a robot stored in the service.
STORED_PREFIX = "stored:"


def _stored_robot(robot_id: str, database_url: str | None) -> RobotModel:
    """A robot of the service's store (``POST /v1/robots``, or a calibrated model's
    ``robot_id``), read from ``database_url`` (default: the service's own setting)."""
    from sqlalchemy.engine import make_url

    from app.db import Store

    if database_url is None:
        from app.settings import Settings

        database_url = Settings.from_env().database_url
    url = make_url(database_url)
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        if not Path(url.database).is_file():  # never create an empty store by reading one
            raise InputError(f"no service store at {url.database}", "robot")
    store = Store.open(database_url)
    try:
        stored = store.get_robot(robot_id)
    finally:
        store.close()
    if stored is None:
        raise InputError(f"no robot with id {robot_id!r} in the store", "robot")
    return RobotModel.from_dict(stored["robot"])


def _load_model(spec: str, variant: str, database_url: str | None = None) -> RobotModel:
    """An example name (``seed``, ...) with ``variant``; ``stored:<id>``, a robot of the
    service's store; or a JSON file: a Robot, or ``{"nominal": Robot, "real": Robot}``."""
    if spec in example_names():
        return load_example(spec, variant)
    if spec.startswith(STORED_PREFIX):
        return _stored_robot(spec[len(STORED_PREFIX) :], database_url)
    path = Path(spec)
    if not path.is_file():
        raise InputError(
            f"{spec!r} is neither an example ({', '.join(example_names())}), "
            f"nor {STORED_PREFIX}<id>, nor a JSON file",
            "robot",
        )
    data = json.loads(path.read_text())
    if isinstance(data, dict) and "nominal" in data and "real" in data:
        data = data[variant]
    return RobotModel.from_dict(data)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``observa study`` (and ``python3 -m app.study``)."""
    d = StudyConfig()
    parser.add_argument(
        "--robot",
        default="seed",
        help="nominal model: an example name (seed, puma560, ur10), stored:<id> (a robot in the "
        'service\'s store), a Robot JSON file, or a JSON file {"nominal": Robot, "real": Robot} '
        "(default: seed)",
    )
    parser.add_argument(
        "--real",
        default=None,
        help="the real robot the measurements come from: an example name, stored:<id> (e.g. "
        "the calibrated model a calibration stored) or a Robot JSON file (default: the "
        "example's 'real' variant, or the file's \"real\" entry)",
    )
    parser.add_argument(
        "--database-url",
        default=None,
        help="the service's store for stored:<id> (default: OBSERVA_DATABASE_URL or the "
        "service's default SQLite file)",
    )
    parser.add_argument("--out", default="study-out", help="output folder (default: study-out)")
    parser.add_argument(
        "--sizes", type=int, nargs="+", default=list(d.sizes), help="subset sizes M"
    )
    parser.add_argument("--draws", type=int, default=d.draws, help="random subsets per M")
    parser.add_argument("--clusters", type=int, default=d.clusters, help="pose clusters")
    parser.add_argument(
        "--cluster-size", type=int, default=d.cluster_size, help="poses per cluster"
    )
    parser.add_argument(
        "--spread-deg", type=float, default=d.spread_deg, help="cluster half-width per joint, deg"
    )
    parser.add_argument(
        "--noise-mm", type=float, default=d.noise_mm, help="σ of each jig reading, mm"
    )
    parser.add_argument(
        "--repeats", type=int, default=d.repeats, help="independent measurement campaigns"
    )
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed")
    parser.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        default=d.estimator,
        help="per-subset calibration: one Gauss-Newton step from the all-pool estimate "
        "(fast) or core.estimation.calibrate for every subset (exact)",
    )
    parser.add_argument(
        "--workers", type=int, default=d.workers, help="processes for --estimator calibrate"
    )
    parser.add_argument(
        "--selection-method", default=d.selection_method, help="select_poses method"
    )
    parser.add_argument(
        "--selection-time-limit",
        type=float,
        default=d.selection_time_limit_s,
        help="select_poses time limit per M, s",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the study from parsed arguments; print where the outputs are. Exit code."""
    try:
        nominal = _load_model(args.robot, "nominal", args.database_url)
        if args.real is not None:
            real = _load_model(args.real, "real", args.database_url)
        elif args.robot in example_names() or _is_pair_file(args.robot):
            real = _load_model(args.robot, "real")
        else:
            raise InputError(
                "a single Robot (JSON file or stored) needs --real, the robot the "
                "measurements come from (e.g. stored:<robot_id of a calibration>)",
                "real",
            )
        config = StudyConfig(
            sizes=tuple(args.sizes),
            draws=args.draws,
            clusters=args.clusters,
            cluster_size=args.cluster_size,
            spread_deg=args.spread_deg,
            noise_mm=args.noise_mm,
            repeats=args.repeats,
            seed=args.seed,
            estimator=args.estimator,
            workers=args.workers,
            selection_method=args.selection_method,
            selection_time_limit_s=args.selection_time_limit,
        )
    except (ValueError, OSError) as exc:
        print(f"observa study: {exc}", file=sys.stderr)
        return 2
    name = args.robot if args.robot in example_names() else nominal.name
    try:
        result = run_study(nominal, real, config, progress=not args.no_progress, robot_name=name)
    except (InputError, SelectionError) as exc:  # bad input found by the engine (M too small)
        print(f"observa study: {exc}", file=sys.stderr)
        return 2
    paths = write_outputs(result, args.out)
    summary = result.summary()
    _print_summary(summary, paths, sys.stdout.write)
    failed = failed_checks(summary)
    if failed:
        print(f"observa study: {len(failed)} check(s) failed: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def failed_checks(summary: dict[str, Any]) -> list[str]:
    """``"M=<m>: <check>"`` for every check of the summary that did not pass."""
    sizes = summary["sizes"]
    return [f"M={e['M']}: {name}" for e in sizes for name, ok in e["checks"].items() if not ok]


def _is_pair_file(spec: str) -> bool:
    path = Path(spec)
    if not path.is_file():
        return False
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and "nominal" in data and "real" in data


def _print_summary(
    summary: dict[str, Any], paths: dict[str, Path], write: Callable[[str], Any]
) -> None:
    pool = summary["pool"]
    write(
        f"{summary['robot']}: {pool['poses']} poses, O1(all) = {pool['o1_all_poses']:.4g}, "
        f"RMS with all poses {pool['rms_all_poses_mm']:.4f} mm "
        f"(nominal {pool['nominal_rms_mm']:.3f} mm)\n"
    )
    write(
        "   M  Spearman(O1,RMS)  Spearman(O1,pred)  top-decile RMS  bottom-decile RMS  "
        "best random O1  selected O1  selected RMS  selected pred\n"
    )
    for e in summary["sizes"]:
        s = e["selected"]
        write(
            f"{e['M']:4d}  {e['spearman_o1_rms']:16.3f}  {e['spearman_o1_predicted_rms']:17.3f}  "
            f"{e['top_decile_o1_median_rms_mm']:14.4f}  {e['bottom_decile_o1_median_rms_mm']:17.4f}"
            f"  {e['random_best_o1']:14.4f}  {s['o1']:11.4f}  {s['rms_mm']:12.4f}  "
            f"{s['predicted_rms_mm']:13.4f}\n"
        )
    write(f"checks {'pass' if summary['all_checks_pass'] else 'FAIL'}; ")
    write(f"elapsed {summary['elapsed_s']:.1f} s; outputs: {', '.join(map(str, paths.values()))}\n")


def main(argv: Sequence[str] | None = None) -> int:
    """``python3 -m app.study``."""
    from app.cli import DefaultsHelpFormatter

    parser = argparse.ArgumentParser(
        prog="observa study", description=DESCRIPTION, formatter_class=DefaultsHelpFormatter
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))
