"""The version comes from one place: installed metadata, else the source tree's pyproject."""

from __future__ import annotations

import tomllib
from importlib import metadata
from pathlib import Path

import pytest

from app import version

ROOT = Path(__file__).resolve().parents[2]


def _pyproject_version() -> str:
    with open(ROOT / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)["project"]["version"]


def test_version_is_the_projects() -> None:
    assert version.__version__ == version.package_version() == _pyproject_version()


def test_source_tree_fallback(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    def not_installed(name: str) -> str:
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "version", not_installed)
    assert version.package_version() == _pyproject_version()
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "observa"\nversion = "9.8.7"\n')
    monkeypatch.setattr(version, "_PYPROJECT", tmp_path / "pyproject.toml")
    assert version.package_version() == "9.8.7"
    monkeypatch.setattr(version, "_PYPROJECT", tmp_path / "missing.toml")
    assert version.package_version() == version.UNKNOWN_VERSION
