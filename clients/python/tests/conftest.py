"""Paths of the repository the tests read (golden vectors, Rust sources, binaries) and the
helpers of the tests that run the real Rust pipeline."""

import os
import socket
import subprocess
import time
from pathlib import Path
from typing import Any, List

import pytest
import zenoh

from hybrid_wpg import Client

#: Root of the hybrid-wpg repository (clients/python/tests → ../../..).
REPO = Path(__file__).resolve().parents[3]
#: Golden byte vectors written by `common/tests/golden.rs`.
GOLDEN = REPO / "common" / "tests" / "golden"
#: Where `cargo build --bins` puts the Rust binaries.
BIN_DIR = Path(os.environ.get("WPG_BIN_DIR", REPO / "target" / "debug"))
BINARIES = ("wpg", "wpg-stages")


def missing_binaries() -> List[str]:
    """The Rust binaries that are not built."""
    return [b for b in BINARIES if not (BIN_DIR / b).is_file()]


def require_binaries() -> None:
    """Skip (with the reason) when the Rust binaries are missing; fail instead when
    ``WPG_REQUIRE_LIVE`` is set, as the repository's test command does."""
    missing = missing_binaries()
    if missing:
        why = (f"Rust binaries not built in {BIN_DIR}: {', '.join(missing)} "
               "(run `cargo build --bins` at the repository root)")
        if os.environ.get("WPG_REQUIRE_LIVE"):
            pytest.fail(why)
        pytest.skip(why)


def free_port() -> int:
    """A free TCP port on loopback."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def client_when_up(process: "subprocess.Popen", timeout: float = 60.0, **kwargs: Any) -> Client:
    """A :class:`hybrid_wpg.Client` of the router ``process`` (a ``wpg up``) is starting: a
    client-mode session cannot open before its router listens, so this tries again until it
    does, failing at once if the launcher exited."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return Client(**kwargs)
        except zenoh.ZError:
            if process.poll() is not None:
                pytest.fail(f"wpg up exited with {process.returncode} before its router listened")
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
