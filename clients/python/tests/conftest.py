"""Paths of the repository the tests read (golden vectors, Rust sources, binaries)."""

from pathlib import Path

#: Root of the hybrid-wpg repository (clients/python/tests → ../../..).
REPO = Path(__file__).resolve().parents[3]
#: Golden byte vectors written by `common/tests/golden.rs`.
GOLDEN = REPO / "common" / "tests" / "golden"
