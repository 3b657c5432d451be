"""The project's own documentation is complete without anything outside the repository: the
README links files that exist, and docs/ names every path, kind and index the code has."""

from __future__ import annotations

import json
import re
from pathlib import Path

from core.vocabulary import CONVENTION_NAMES, CRITERIA, MEASURES, METHODS, ROBUST_LOSSES, STATUSES

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "CHANGELOG.md", "docs/conventions.md", "docs/api.md")


def test_docs_link_only_files_in_the_repository() -> None:
    for name in DOCS:
        text = (ROOT / name).read_text(encoding="utf-8")
        assert "../shared" not in text, name
        for target in re.findall(r"\]\(([^)#]+)\)", text):
            if not target.startswith(("http://", "https://")):
                assert (ROOT / name).parent.joinpath(target).resolve().exists(), (name, target)


def test_conventions_name_every_kind_convention_and_index() -> None:
    text = (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8")
    for word in (*MEASURES, *CONVENTION_NAMES, *CRITERIA, "O1", "O2", "O3", "O4", "O5", "logdet"):
        assert f"`{word}`" in text, word
    for name in ("j{i}.theta", "j{i}.beta", "base.x", "tool.x", "predicted_rms_mm"):
        assert name in text, name


def test_api_lists_every_path_and_the_result_vocabulary() -> None:
    text = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")
    paths = json.loads((ROOT / "openapi.json").read_text(encoding="utf-8"))["paths"]
    for path, item in paths.items():
        shown = re.sub(r"\{[^}]+\}", "{id}", path)
        for method in item:
            pattern = rf"{method.upper()} [^|]*{re.escape(shown)}(?![\w/])"
            assert re.search(pattern, text), (method, path)
    for word in (*STATUSES, *METHODS, *ROBUST_LOSSES):
        assert word in text, word
