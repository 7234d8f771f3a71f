"""swarm.report.figures: the painter started before the series exist draws every figure, and a
painter that dies or is never used loses no figure and leaves no process behind."""
from __future__ import annotations

import os
import signal

import pytest
from repo_support import REPO

from messages.run_folder import FIGURES
from swarm import children
from swarm.report.figures import Painter
from swarm.report.logs import read_run
from swarm.report.metrics import series
from swarm.run.lockstep import run_lockstep
from swarm.scenario import file as scenario_mod

# xdist: the module-scoped run is made once, on one worker
pytestmark = pytest.mark.xdist_group("figures")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run_series(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    sc = scenario_mod.load(REPO / "configs" / "paper_v5.toml")
    run_lockstep(sc, out, duration_s=4.0)
    return sc, series(sc, read_run(out, sc.sysids, sc.companion.origin))


def _drawn(out) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.read_bytes()[:8] == PNG_MAGIC)


def test_a_painter_started_early_draws_every_figure(run_series, tmp_path):
    sc, rs = run_series
    painter = Painter().start()
    paths = painter.draw(rs, tmp_path, sc.name)
    assert sorted(p.name for p in paths) == sorted(FIGURES)
    assert _drawn(tmp_path) == sorted(FIGURES)


def test_a_dead_painter_loses_no_figure(run_series, tmp_path):
    sc, rs = run_series
    assert children.context() is not None       # Linux: there is a fork server
    painter = Painter().start()
    painter._starting.wait(60.0)                 # started on a thread of its own
    os.kill(painter._process.pid, signal.SIGKILL)
    painter._process.join(30.0)
    painter.draw(rs, tmp_path, sc.name)          # drawn here instead
    assert _drawn(tmp_path) == sorted(FIGURES)


def test_a_painter_never_given_a_run_stops_on_close():
    painter = Painter().start()
    process = painter._process
    painter.close()
    # Stopped: by itself once its matplotlib import is done (exit 0), or killed after
    # close's 5 s of grace when that import, at nice 10, still runs on a busy machine.
    assert not process.is_alive() and process.exitcode in (0, -signal.SIGKILL)


def test_a_painter_that_cannot_start_loses_no_figure(run_series, tmp_path, monkeypatch):
    sc, rs = run_series
    ctx = children.context()

    class Refused(ctx.Process):
        def start(self):
            raise OSError("no more processes")

    monkeypatch.setattr(ctx, "Process", Refused)
    Painter().start().draw(rs, tmp_path, sc.name)       # drawn here instead
    assert _drawn(tmp_path) == sorted(FIGURES)
