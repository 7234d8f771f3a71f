"""pytest plugin: the formation SITL, a swarm's bus and whole scenario runs as fixtures.

Registered as a ``pytest11`` entry point, so it loads in every pytest run of an
environment where formation-flight is installed. The fixtures are factories; whatever
they start is stopped at the end of the test that asked for it:

- ``formation_sitl(vehicles=1, firmware="px4", speedup=1.0, signing_key=None,
  scenario=None, companion_ports=None, gcs_ports=None, duration_s=None, tlogs=False,
  extra_args=(), gps=None)`` -> ``Sitl``: one formation-sitl process on free loopback
  ports, already streaming, with ``standard`` GNSS errors and still air unless the
  scenario or ``gps`` ("ideal", "rtk", "standard") says otherwise (docs/sitl.md);
  ``.connect(sysid, link="companion"|"gcs")`` gives a pymavlink
  connection that has seen the vehicle's HEARTBEAT; ``.ports[sysid]``; ``.stop()``.
- ``formation_zenoh(connect=None, signing_key=None)`` -> ``Bus``: a Zenoh session on a
  loopback bus (listening on a free port, or joining ``connect``), multicast off.
- ``formation_run(scenario="paper_v5", lockstep=True, duration_s=None, speedup=1.0)``
  -> ``RunResult``: the scenario flown by formation-swarm, its run folder and metrics.

Names are prefixed ``formation_`` so they never shadow a suite's own fixtures. Nothing
heavy is imported until a fixture is used: the plugin loads in every pytest run.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterator

import pytest


@pytest.fixture
def formation_sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Callable[..., Any]]:
    from formation_testing.sitl_process import Sitl

    started: list[Sitl] = []

    def start(vehicles: int | None = None, **options: Any) -> Sitl:
        if vehicles is None and options.get("scenario") is None:
            vehicles = 1
        workdir = Path(tmp_path_factory.mktemp("formation_sitl"))
        sitl = Sitl(workdir, vehicles, **options)
        started.append(sitl)
        return sitl

    yield start
    for sitl in reversed(started):
        sitl.stop()


@pytest.fixture
def formation_zenoh() -> Iterator[Callable[..., Any]]:
    from formation_testing.bus import Bus

    opened: list[Bus] = []

    def open_bus(connect: str | list[str] | None = None, **options: Any) -> Bus:
        bus = Bus(connect, **options)
        opened.append(bus)
        return bus

    yield open_bus
    for bus in reversed(opened):
        bus.close()


@pytest.fixture
def formation_run(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Any]:
    from formation_testing.runs import run_scenario

    def run(scenario: str | Path = "paper_v5", **options: Any):
        return run_scenario(Path(tmp_path_factory.mktemp("formation_run")), scenario, **options)

    return run
