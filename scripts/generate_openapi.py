"""Write the app's OpenAPI document to ``openapi.json`` at the repository root.

Usage (from the repository root)::

    python3 scripts/generate_openapi.py          # rewrite openapi.json
    python3 scripts/generate_openapi.py --check  # exit 1 if openapi.json differs from the app

``tests/app/test_openapi.py`` fails when the committed file differs from ``app.openapi()``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def openapi_text() -> str:
    """The OpenAPI document of ``app.main:app`` as stable, indented JSON text."""
    sys.path.insert(0, str(ROOT))
    from app.main import create_app

    document: dict[str, Any] = create_app().openapi()
    return json.dumps(document, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write (or with ``--check`` compare) ``openapi.json``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    parser.add_argument("--output", type=Path, default=ROOT / "openapi.json")
    args = parser.parse_args(argv)
    text = openapi_text()
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else ""
        if current != text:
            print(f"{args.output} is out of date: run python3 scripts/generate_openapi.py")
            return 1
        return 0
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
