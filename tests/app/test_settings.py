"""Settings come from OBSERVA_* environment variables; bad values are named."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.settings import Settings, SettingsError, default_database_url, get_settings


def test_defaults() -> None:
    s = Settings.from_env({"HOME": "/home/u", "XDG_DATA_HOME": "/data/xdg"})
    assert s.database_url == "sqlite:////data/xdg/observa/observa.db"
    assert s.api_key is None and s.cors_origins == ()
    assert s.max_body_bytes == 16 * 1024 * 1024 and s.max_candidates == 20_000
    assert default_database_url({}).endswith(str(Path(".local/share/observa/observa.db")))


def test_every_variable_is_read() -> None:
    s = Settings.from_env(
        {
            "OBSERVA_DATABASE_URL": "postgresql+psycopg://u:p@db/observa",
            "OBSERVA_API_KEY": "k",
            "OBSERVA_MAX_BODY_BYTES": "1000",
            "OBSERVA_MAX_CANDIDATES": "50",
            "OBSERVA_MAX_TIME_LIMIT_S": "2.5",
            "OBSERVA_ENGINE_WORKERS": "3",
            "OBSERVA_ENGINE_PROCESSES": "0",
            "OBSERVA_CORS_ORIGINS": "https://a.example, https://b.example",
        }
    )
    assert s.database_url.startswith("postgresql+psycopg://")
    assert (s.api_key, s.max_body_bytes, s.max_candidates) == ("k", 1000, 50)
    assert (s.max_time_limit_s, s.engine_workers, s.engine_processes) == (2.5, 3, False)
    assert s.cors_origins == ("https://a.example", "https://b.example")


@pytest.mark.parametrize(
    "name,value",
    [
        ("OBSERVA_MAX_BODY_BYTES", "big"),
        ("OBSERVA_MAX_BODY_BYTES", "0"),
        ("OBSERVA_MAX_CANDIDATES", "-5"),
        ("OBSERVA_MAX_TIME_LIMIT_S", "nan"),
        ("OBSERVA_ENGINE_WORKERS", "1.5"),
        ("OBSERVA_ENGINE_PROCESSES", "maybe"),
    ],
)
def test_bad_values_name_the_variable(name: str, value: str) -> None:
    with pytest.raises(SettingsError, match=name):
        Settings.from_env({name: value})


def test_get_settings_is_cached_and_reads_the_environment(monkeypatch) -> None:
    get_settings.cache_clear()
    monkeypatch.setenv("OBSERVA_DATABASE_URL", "sqlite:///x.db")
    try:
        assert get_settings() is get_settings()
        assert get_settings().database_url == "sqlite:///x.db"
    finally:
        get_settings.cache_clear()


def test_module_app_reads_env_in_lifespan(monkeypatch, tmp_path) -> None:
    """``app.main:app`` opens the store named by the environment when it starts."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    from app.main import app

    get_settings.cache_clear()
    monkeypatch.setenv("OBSERVA_DATABASE_URL", f"sqlite:///{tmp_path / 'env.db'}")
    monkeypatch.setenv("OBSERVA_ENGINE_PROCESSES", "0")
    try:
        with TestClient(app) as client:
            assert client.get("/v1/robots/seed").status_code == 200
        assert (tmp_path / "env.db").exists()
    finally:
        get_settings.cache_clear()
