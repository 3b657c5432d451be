"""The observa command line: serve options reach uvicorn; study is delegated to app.study."""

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
