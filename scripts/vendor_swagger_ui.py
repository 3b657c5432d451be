"""Vendor the Swagger UI files that ``/docs`` serves into ``app/static/swagger-ui/``.

Fetches the npm package ``swagger-ui-dist`` with ``npm pack`` (the npm registry is the only
network access), copies the few files the page needs with their licence texts, and records the
exact version and the tarball's integrity hash in ``VERSION``. Rerun to upgrade::

    python3 scripts/vendor_swagger_ui.py            # newest 5.x
    python3 scripts/vendor_swagger_ui.py 5.36.0     # an exact version
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

PACKAGE = "swagger-ui-dist"
DEFAULT_SPEC = "5"  # Swagger UI 5 reads OpenAPI 3.1, which FastAPI emits; 4.x cannot.
TARGET = Path(__file__).resolve().parent.parent / "app" / "static" / "swagger-ui"
# What the page loads, and the licence texts that must travel with it.
FILES = (
    "swagger-ui-bundle.js",
    "swagger-ui.css",
    "favicon-32x32.png",
    "LICENSE",
    "NOTICE",
    "swagger-ui-bundle.js.LICENSE.txt",
)


def vendor(spec: str = DEFAULT_SPEC, target: Path = TARGET) -> str:
    """Download ``swagger-ui-dist@spec`` and copy :data:`FILES` into ``target``; the version."""
    with tempfile.TemporaryDirectory() as tmp:
        packed = subprocess.run(
            ["npm", "pack", f"{PACKAGE}@{spec}", "--json", "--silent"],
            cwd=tmp,
            check=True,
            capture_output=True,
            text=True,
        )
        info = json.loads(packed.stdout)[0]
        with tarfile.open(Path(tmp) / info["filename"]) as tar:
            tar.extractall(tmp, filter="data")
        source = Path(tmp) / "package"
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        for name in FILES:
            shutil.copyfile(source / name, target / name)
    (target / "VERSION").write_text(
        f"{PACKAGE} {info['version']}\nintegrity {info['integrity']}\n"
        f"licence Apache-2.0 (LICENSE, NOTICE; bundled third-party notices in "
        f"swagger-ui-bundle.js.LICENSE.txt)\nvendored by scripts/vendor_swagger_ui.py\n",
        encoding="utf-8",
    )
    return str(info["version"])


if __name__ == "__main__":
    version = vendor(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_SPEC)
    print(f"vendored {PACKAGE} {version} into {TARGET}")
