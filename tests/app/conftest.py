"""Fixtures: a test client over a fresh SQLite file per test (explicit Settings, no env)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

from app.main import create_app
from app.settings import Settings


@pytest.fixture
def db_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'observa.db'}"


@pytest.fixture
def make_client(db_url: str) -> Iterator[Callable[..., TestClient]]:
    """``make_client(**settings)``: a started client on the test's SQLite file.

    The engine runs in threads here (fast start); ``test_runner.py`` covers worker processes.
    """
    opened: list[TestClient] = []

    def make(**overrides: object) -> TestClient:
        overrides.setdefault("engine_processes", False)
        settings = Settings(database_url=str(overrides.pop("database_url", db_url)), **overrides)
        client = TestClient(create_app(settings))
        client.__enter__()
        opened.append(client)
        return client

    yield make
    for client in opened:
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client: Callable[..., TestClient]) -> TestClient:
    return make_client()
