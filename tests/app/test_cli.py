"""The observa command line: serve options reach uvicorn; study is delegated to app.study; keys
create, list and revoke API keys in the store of OBSERVA_DATABASE_URL."""

from __future__ import annotations

import argparse

import pytest

from app import cli


def test_serve_passes_host_and_port_to_uvicorn(monkeypatch) -> None:
    import uvicorn

    seen = {}
    monkeypatch.setattr(uvicorn, "run", lambda target, **kw: seen.update(target=target, **kw))
    assert cli.main(["serve", "--host", "127.0.0.1", "--port", "8123"]) == 0
    assert seen["target"] == "app.main:app"
    assert (seen["host"], seen["port"], seen["reload"]) == ("127.0.0.1", 8123, False)


def test_serve_with_the_distributed_queue_on_sqlite_is_one_line(monkeypatch, capsys) -> None:
    """OBSERVA_QUEUE=procrastinate needs PostgreSQL: said in one line, exit 2, no server."""
    import uvicorn

    monkeypatch.setattr(uvicorn, "run", lambda *a, **kw: pytest.fail("uvicorn started"))
    monkeypatch.setenv("OBSERVA_QUEUE", "procrastinate")
    monkeypatch.setenv("OBSERVA_DATABASE_URL", "sqlite:///observa.db")
    assert cli.main(["serve"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("observa serve: ")
    assert "OBSERVA_DATABASE_URL" in err[0] and "postgresql" in err[0]
    monkeypatch.setenv("OBSERVA_QUEUE", "bogus")
    assert cli.main(["serve"]) == 2
    assert "OBSERVA_QUEUE" in capsys.readouterr().err


def test_unknown_serve_option_is_an_error() -> None:
    with pytest.raises(SystemExit):
        cli.main(["serve", "--bogus"])


def test_study_is_delegated(monkeypatch) -> None:
    import app.study

    got = {}

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--subsets", type=int)

    def run(args: argparse.Namespace) -> int:
        got["subsets"] = args.subsets
        return 3

    monkeypatch.setattr(app.study, "add_arguments", add_arguments)
    monkeypatch.setattr(app.study, "run", run)
    assert cli.main(["study", "--subsets", "7"]) == 3
    assert got == {"subsets": 7}


def _quick_study(tmp_path, *extra: str) -> list[str]:
    return ["study", "--draws", "4", "--repeats", "1", "--estimator", "gauss-newton",
            "--selection-method", "exchange", "--no-progress", "--out", str(tmp_path / "out"),
            *extra]  # fmt: skip


def test_study_input_errors_are_one_line_not_a_traceback(tmp_path, capsys) -> None:
    assert cli.main(_quick_study(tmp_path, "--sizes", "10")) == 2
    err = capsys.readouterr().err
    assert err.startswith("observa study: ") and err.count("\n") == 1, err
    assert "Traceback" not in err and "27 identifiable parameters" in err


def test_failed_study_checks_exit_nonzero_naming_them(tmp_path, capsys, monkeypatch) -> None:
    import app.study.results

    real_summary = app.study.results.study_summary

    def one_check_fails(result):  # the real summary, with one check turned to a failure
        summary = real_summary(result)
        summary["sizes"][0]["checks"]["selected_o1_at_least_best_random"] = False
        return summary

    assert cli.main(_quick_study(tmp_path, "--sizes", "40")) == 0
    monkeypatch.setattr(app.study.results, "study_summary", one_check_fails)
    assert cli.main(_quick_study(tmp_path, "--sizes", "40")) == 1
    err = capsys.readouterr().err
    assert "1 check(s) failed: M=40: selected_o1_at_least_best_random" in err


@pytest.mark.parametrize(
    ("argv", "shown"),
    [
        (
            ["study", "--help"],
            [
                "--draws DRAWS random subsets per M (default: 500)",
                "jig reading, mm (default: 0.02)",
                "subset sizes M (default: [60, 90, 120])",
            ],
        ),
        (["serve", "--help"], ["(default 127.0.0.1)", "uvicorn's log level (default: info)"]),
    ],
)
def test_help_shows_the_defaults(argv, shown, capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        cli.main(argv)
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for default in shown:
        assert default in text, (default, text)


def test_simulate_fills_in_a_plan(tmp_path, capsys) -> None:
    """The plan's rows come back with the 'real' robot's values (noise-free here: exactly its
    TCP), the ids kept, gross errors where reported; bad input is one line, exit 2."""
    import numpy as np

    from core.kinematics import tcp_positions
    from core.measurement_io import format_plan_csv, parse_measurement_table
    from core.robot import RobotModel, load_example

    q = np.random.default_rng(1).uniform(-90, 90, size=(12, 6))
    kinds = ["x", "y", "z", "position"] * 3
    ids = [f"p{i}" for i in range(12)]
    plan = tmp_path / "plan.csv"
    plan.write_text(format_plan_csv(ids, q, kinds))
    out, real_out = tmp_path / "measured.csv", tmp_path / "real.json"
    argv = ["simulate", "--plan", str(plan), "--out", str(out), "--real-out", str(real_out)]
    assert cli.main([*argv, "--noise-mm", "1e-12", "--perturb-mm", "1", "--gross", "2"]) == 0
    table = parse_measurement_table(out.read_text())
    assert table.ids == tuple(ids) and list(table.kinds) == kinds
    import json

    real = RobotModel.from_dict(json.loads(real_out.read_text()))
    assert real != load_example("seed") and "perturbed" in real.name
    p = tcp_positions(real, q)
    first = np.array([p[i, "xyz".index(k)] if k in "xyz" else p[i, 0] for i, k in enumerate(kinds)])
    off = np.abs(table.values[:, 0] - first) > 1.0
    assert off.sum() == 2  # the two gross errors (2 mm), everything else exact
    np.testing.assert_allclose(table.values[~off, 0], first[~off], atol=1e-6)
    err = capsys.readouterr().err
    assert "12 measurements" in err and "gross errors at" in err
    assert cli.main(["simulate", "--plan", str(tmp_path / "none.csv")]) == 2
    assert cli.main(["simulate", "--plan", str(plan), "--gross", "13"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all(line.startswith("observa simulate: ") for line in err)


def test_urdf_prints_the_chain_as_robot_json(capsys) -> None:
    import json
    from pathlib import Path

    from app.cli import main

    data = Path(__file__).resolve().parents[2] / "core" / "data"
    assert main(["urdf", str(data / "puma560_track.urdf")]) == 0
    robot = json.loads(capsys.readouterr().out)
    assert robot["convention"] == "urdf" and robot["joints"][0]["type"] == "prismatic"
    assert "urdf" not in robot and robot["tip_link"] == "flange"
    assert main(["urdf", str(data / "ur10.urdf")]) == 2
    assert "give tip_link" in capsys.readouterr().err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from app.version import __version__

    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"observa {__version__}"


def test_keys_create_list_revoke(monkeypatch, tmp_path, capsys) -> None:
    from app.access import KeyStore
    from app.db import Store

    url = f"sqlite:///{tmp_path / 'keys.db'}"
    monkeypatch.setenv("OBSERVA_DATABASE_URL", url)
    assert cli.main(["keys", "create", "--workspace", "cell-3", "--scope", "read"]) == 0
    token = capsys.readouterr().out.strip()
    assert token.startswith("obs_") and len(token) > 50  # stdout is the token alone
    ops = ["keys", "create", "--workspace", "cell-4", "--scope", "admin", "--name", "ops"]
    assert cli.main(ops) == 0
    capsys.readouterr()
    assert cli.main(["keys", "list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split("\t")[:4] == ["id", "workspace", "scope", "name"]
    rows = [line.split("\t") for line in lines[1:]]
    assert [r[1:4] for r in rows] == [["cell-3", "read", "-"], ["cell-4", "admin", "ops"]]
    assert all(r[5] == "-" for r in rows) and token not in "\n".join(lines)
    store = Store.open(url)
    assert KeyStore(store).verify(token).workspace == "cell-3"
    assert cli.main(["keys", "revoke", rows[0][0]]) == 0
    assert KeyStore(store).verify(token) is None
    store.close()
    assert cli.main(["keys", "revoke", rows[0][0]]) == 1  # no longer active
    assert cli.main(["keys", "revoke", "0123456789abcdef"]) == 1
    capsys.readouterr()
    assert cli.main(["keys", "list"]) == 0
    assert capsys.readouterr().out.splitlines()[1].split("\t")[5] != "-"


def test_keys_create_refuses_bad_scope_and_workspace(monkeypatch, tmp_path, capsys) -> None:
    monkeypatch.setenv("OBSERVA_DATABASE_URL", f"sqlite:///{tmp_path / 'keys.db'}")
    with pytest.raises(SystemExit):
        cli.main(["keys", "create", "--workspace", "w", "--scope", "root"])
    assert cli.main(["keys", "create", "--workspace", "two words", "--scope", "read"]) == 2
    assert "workspace" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["keys", "create", "--scope", "read"])  # --workspace is required


def test_simulate_measures_a_plan_under_its_payloads(tmp_path) -> None:
    """A plan with a payload_kg column: each row measured under its payload (a compliant
    'real' robot deflects), the column carried into the output."""
    import json
    from dataclasses import replace

    import numpy as np

    from core.compliance import model_loads, robot_forward_kinematics
    from core.measurement_io import format_plan_csv, parse_measurement_table
    from core.robot import load_example

    real = load_example("puma560", "real")
    real = replace(real, joints=tuple(replace(j, compliance=20.0) for j in real.joints))
    (tmp_path / "real.json").write_text(json.dumps(real.to_dict()))
    q = np.random.default_rng(2).uniform(-60, 60, size=(4, 6))
    plan = tmp_path / "plan.csv"
    plan.write_text(format_plan_csv(list("abcd"), q, "position", payload_kg=[[0, 20]] * 4))
    out = tmp_path / "measured.csv"
    argv = ["simulate", "--robot", "puma560", "--real", str(tmp_path / "real.json")]
    assert cli.main([*argv, "--plan", str(plan), "--out", str(out), "--noise-mm", "1e-12"]) == 0
    table = parse_measurement_table(out.read_text())
    assert table.ids[:2] == ("a.p1", "a.p2")
    np.testing.assert_array_equal(table.payload_kg, [0, 20] * 4)
    rows = np.repeat(q, 2, axis=0)
    loads = model_loads(real, table.payload_kg, rows.shape[0])
    expected = robot_forward_kinematics(real, rows, loads)[:, :3, 3]
    np.testing.assert_allclose(table.values[:, :3], expected, atol=1e-6)
    assert np.linalg.norm(table.values[1, :3] - table.values[0, :3]) > 0.05  # it bends
