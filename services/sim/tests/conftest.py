"""Fixtures of the simulator tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from generated_walks import generated


@pytest.fixture(scope="session")
def steer10(tmp_path_factory) -> Path:
    """`hardware_steer10` through the offline pipeline with the IK."""
    return generated(tmp_path_factory, "hardware_steer10")
