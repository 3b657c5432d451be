"""compose.yaml (api + worker + PostgreSQL): Docker cannot run here, so the file is read and its
commands and settings are checked against the real CLI and Settings."""

from __future__ import annotations

import inspect
import re
import tomllib
from pathlib import Path

import pytest

from app import settings as settings_module
from app.cli import build_parser
from app.settings import Settings

yaml = pytest.importorskip("yaml")

ROOT = Path(__file__).resolve().parents[2]


def _compose() -> dict:
    return yaml.safe_load((ROOT / "compose.yaml").read_text())


def _interpolated(value: str) -> str:
    """Compose's ``${NAME:-default}`` with NAME unset: the default."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


def test_compose_runs_api_worker_and_postgres_with_real_commands() -> None:
    services = _compose()["services"]
    assert set(services) == {"postgres", "api", "worker"}
    parser = build_parser()
    for name, command in (("api", "serve"), ("worker", "worker")):
        argv = services[name]["command"]
        assert argv[0] == "observa"
        args, rest = parser.parse_known_args(argv[1:])
        assert args.command == command and rest == []
        assert services[name]["build"]["args"]["EXTRAS"] == "[postgres]"
        assert "postgres" in services[name]["depends_on"]


def test_compose_settings_are_real_and_point_at_the_postgres_service() -> None:
    services = _compose()["services"]
    source = inspect.getsource(settings_module)
    pg = services["postgres"]["environment"]
    for name in ("api", "worker"):
        env = {k: _interpolated(str(v)) for k, v in services[name]["environment"].items()}
        for key in env:
            assert f'"{key}"' in source, f"{key} is not a setting"
        active = Settings.from_env(env)
        assert active.queue == "procrastinate"
        from sqlalchemy.engine import make_url

        url = make_url(active.database_url)
        assert url.drivername == "postgresql+psycopg" and url.host == "postgres"
        assert url.username == pg["POSTGRES_USER"] and url.database == pg["POSTGRES_DB"]
        assert url.password == _interpolated(pg["POSTGRES_PASSWORD"])


def test_the_image_installs_the_extra_compose_asks_for() -> None:
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert any(d.startswith("procrastinate") for d in extras["postgres"])
    assert any(d.startswith("psycopg") for d in extras["postgres"])
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "ARG EXTRAS" in dockerfile and '".${EXTRAS}"' in dockerfile
