"""Shared fixtures: the repository's configs, a fresh fleet builder, and (through
``pytest_plugins``) the fixtures of the support modules, so test modules name a fixture
as an argument and never import it."""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest
from repo_support import AIRFRAME_TOML, AUTOPILOT_TOML, REPO

pytest_plugins = ("inproc_companion", "sitl_support", "fuzz_support", "netns_support")


def pytest_xdist_auto_num_workers(config):
    """How many workers ``-n auto`` (pyproject's addopts) starts: two a core, since half
    the suite's time is spent waiting on real time (flights at x1-x4, MAVSDK, MAVProxy);
    none with ``-s``, whose prints a worker would swallow; PYTEST_XDIST_AUTO_NUM_WORKERS
    if set, as xdist's own rule has it."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return int(os.environ["PYTEST_XDIST_AUTO_NUM_WORKERS"])
    if config.getoption("capture") == "no":
        return 0
    return 2 * len(os.sched_getaffinity(0))


def pytest_configure(config):
    """Before the workers start, compile the numba kernels once into their on-disk cache
    (sitl.cache_dir), by a one-second lockstep run of the paper's V and one of its field
    variant (both at once: two cores). With a cold cache every worker and every SITL or
    lockstep child started before the first compile finished compiled them all itself,
    12-15 CPU-seconds each, at once, on a fresh clone; the late ones then missed their
    start-up deadlines. Nothing to do with a warm cache, or without workers."""
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return
    from sitl import cache_dir
    cache = cache_dir("numba")
    if all(any(cache.glob(f"{pkg}_*")) for pkg in ("sitl", "companion", "kernels")):
        return
    with tempfile.TemporaryDirectory(prefix="numba-warm-") as tmp:
        runs = [subprocess.Popen([sys.executable, "-m", "swarm.cli", "run",
                                  str(REPO / "configs" / f"{name}.toml"), "--lockstep",
                                  "--duration", "1", "--quiet", "--out", f"{tmp}/{name}"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                for name in ("paper_v5", "paper_v5_field")]
        for r in runs:      # an optimisation only: a run that fails, fails again in a test
            try:
                r.wait(timeout=600)
            except subprocess.TimeoutExpired:
                r.kill()
                r.wait()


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
