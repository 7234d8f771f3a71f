"""Shared fixtures: the repository's configs and a fresh fleet builder."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
AIRFRAME_TOML = REPO / "configs" / "airframes" / "paper_mav.toml"
AUTOPILOT_TOML = REPO / "configs" / "autopilot.toml"


@pytest.fixture(scope="session")
def airframe():
    from sitl.airframe import load_airframe
    return load_airframe(AIRFRAME_TOML)


@pytest.fixture(scope="session")
def autopilot_params():
    from sitl.autopilot import load_autopilot
    return load_autopilot(AUTOPILOT_TOML)


@pytest.fixture
def make_fleet(airframe, autopilot_params):
    """make_fleet(n=1, speed=15, alt=100) -> Fleet of n vehicles 50 m apart, heading north."""
    from sitl.fleet import Fleet, InitialCondition

    def make(n: int = 1, speed_mps: float = 15.0, alt_m: float = 100.0):
        ics = [InitialCondition(np.array([0.0, 50.0 * i, -alt_m]), speed_mps, 0.0)
               for i in range(n)]
        return Fleet(airframe, autopilot_params, ics)
    return make


def our_processes(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (a test's private path):
    how a test proves a run left nothing behind."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if marker in cmdline:
            found.append(cmdline)
    return found
