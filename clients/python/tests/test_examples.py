"""The examples work as written: each runs against a real `wpg up` (internal clock, its own
router port) and produces what it says."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path
from typing import Iterator

import pytest

from conftest import BIN_DIR, REPO, client_when_up, free_port, require_binaries
from hybrid_wpg import keys

pytestmark = pytest.mark.live

EXAMPLES = REPO / "clients" / "python" / "examples"


@pytest.fixture(scope="module")
def endpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A running pipeline on the wall clock; its router endpoint."""
    require_binaries()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path_factory.mktemp("examples") / "wpg-up.log"
    with open(log, "wb") as out:
        up = subprocess.Popen([str(BIN_DIR / "wpg"), "up", "--router", endpoint], cwd=REPO,
                              stdout=out, stderr=subprocess.STDOUT)
    try:
        with client_when_up(up, robot="humanoid28", connect=[endpoint]) as c:
            c.wait_alive(keys.PIPELINE, timeout=120.0)
        yield endpoint
    finally:
        up.terminate()
        up.wait(timeout=30)


def run(script: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(EXAMPLES / script), *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_scripted_walk_recorder_and_live_plot(endpoint: str, tmp_path: Path) -> None:
    # The recorder and the plot watch while the scripted walk walks.
    recorder = run("record_csv.py", "--connect", endpoint, "--out", str(tmp_path / "rec"),
                   "--seconds", "9")
    plot = run("live_plot.py", "--connect", endpoint, "--save", str(tmp_path / "live.png"),
               "--seconds", "8")
    walk = run("scripted_walk.py", "--connect", endpoint, "--steps", "2")
    out, _ = walk.communicate(timeout=120)
    assert walk.returncode == 0, out
    acks = [line for line in out.splitlines() if line.startswith("tick ")]
    assert len(acks) == 4 and all("accepted" in a for a in acks), out
    assert "standing at tick" in out, out
    rec_out, _ = recorder.communicate(timeout=60)
    assert recorder.returncode == 0, rec_out
    plot_out, _ = plot.communicate(timeout=60)
    assert plot.returncode == 0, plot_out
    png = (tmp_path / "live.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    rows = list(csv.reader(open(tmp_path / "rec" / "trajectory.csv")))
    assert rows[0][0] == "tick" and len(rows) > 500, len(rows)
    ticks = [int(r[0]) for r in rows[1:]]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks))), "no lost tick in the recording"
