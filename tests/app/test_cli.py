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
