"""The package's version, read in one place: the installed distribution's metadata, or, for a
source tree that is not installed, its ``pyproject.toml``."""

from __future__ import annotations

import tomllib
from importlib import metadata
from pathlib import Path

#: The distribution name in ``pyproject.toml``.
DISTRIBUTION = "observa"
#: What a tree that is neither installed nor has its ``pyproject.toml`` reports.
UNKNOWN_VERSION = "0+unknown"

_PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def package_version() -> str:
    """``observa``'s version (PEP 440 text): the installed metadata, else the source tree's
    ``pyproject.toml`` ``[project] version``, else :data:`UNKNOWN_VERSION`."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        pass
    try:
        with open(_PYPROJECT, "rb") as fh:
            return str(tomllib.load(fh)["project"]["version"])
    except (OSError, KeyError, tomllib.TOMLDecodeError):
        return UNKNOWN_VERSION


__version__ = package_version()
