"""Access figures: what checking an API key costs per request, and what a slow password hash
would cost instead (app.access explains why a keyed SHA-256 is sound for 256-bit random tokens).

Prints, on a fresh SQLite store in a temporary directory:

* the HMAC-SHA256 digest of a token's secret (what the store compares), µs;
* scrypt (n=2^14, r=8, p=1) and PBKDF2-HMAC-SHA256 (600,000 iterations, OWASP 2023) of the same
  secret, ms: the per-request CPU a password hash would add (and hand to a client sending
  wrong keys);
* ``authenticate_stored`` for a valid stored key, a wrong key, and an open store (one SELECT
  each), µs, median and p95;
* ``reverify``: the check a job's replay makes that its submitting key is still active (one
  SELECT by id, no hash), µs.

Usage::

    python3 bench/access.py [--repeat 2000]
"""

from __future__ import annotations

import argparse
import hashlib
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.access import KeyStore, authenticate_stored, digest, reverify  # noqa: E402
from app.db import Store  # noqa: E402

SCRYPT = {"n": 2**14, "r": 8, "p": 1}
PBKDF2_ITERATIONS = 600_000


def _times(call: Callable[[], object], repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        start = time.perf_counter()
        call()
        out.append(time.perf_counter() - start)
    return out


def _line(label: str, seconds: list[float], unit: str = "us") -> str:
    scale = 1e6 if unit == "us" else 1e3
    p95 = sorted(seconds)[max(0, int(0.95 * len(seconds)) - 1)]
    median = statistics.median(seconds) * scale
    return f"{label:<44} median {median:9.1f} {unit}  p95 {p95 * scale:9.1f} {unit}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=2000)
    args = parser.parse_args()
    secret = "x" * 43  # the length of secrets.token_urlsafe(32)
    salt = b"s" * 16
    print(_line("HMAC-SHA256 digest (stored hash)", _times(lambda: digest(salt, secret), 20000)))
    print(
        _line(
            "scrypt n=2^14 r=8 p=1 (not used)",
            _times(lambda: hashlib.scrypt(secret.encode(), salt=salt, **SCRYPT), 5),
            "ms",
        )
    )
    print(
        _line(
            f"PBKDF2-SHA256 {PBKDF2_ITERATIONS} iterations (not used)",
            _times(
                lambda: hashlib.pbkdf2_hmac("sha256", secret.encode(), salt, PBKDF2_ITERATIONS), 3
            ),
            "ms",
        )
    )
    with tempfile.TemporaryDirectory() as root:
        open_store = Store.open(f"sqlite:///{Path(root) / 'open.db'}")
        print(
            _line(
                "authenticate_stored, open store (no keys)",
                _times(lambda: authenticate_stored(open_store, None, None), args.repeat),
            )
        )
        store = Store.open(f"sqlite:///{Path(root) / 'keys.db'}")
        keys = KeyStore(store)
        for i in range(100):
            keys.create(f"w{i}", "write")
        _, token = keys.create("cell-3", "write")
        assert authenticate_stored(store, None, token) is not None
        wrong = token[:-3] + "abc"
        print(
            _line(
                "authenticate_stored, valid key (101 keys)",
                _times(lambda: authenticate_stored(store, None, token), args.repeat),
            )
        )
        print(
            _line(
                "authenticate_stored, wrong secret",
                _times(lambda: authenticate_stored(store, None, wrong), args.repeat),
            )
        )
        principal = authenticate_stored(store, None, token)
        assert principal is not None and reverify(store, principal) == principal
        print(
            _line(
                "reverify, a job's submitting key",
                _times(lambda: reverify(store, principal), args.repeat),
            )
        )
        store.close()
        open_store.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
