"""The figures of a run, by name, and where they are drawn.

swarm.report.plots draws them (matplotlib), in two shares of about equal drawing time
(swarm.report.plots.SHARES), one a core. A ``Painter`` is a child of the fork server
(swarm.children) that imports matplotlib as soon as it starts, which a launcher does
while the run flies, so the half second of that import is off the run's path; given the
run's series it forks once and the two processes draw a share each. The launcher itself
never imports matplotlib. A painter that fails or hangs has its shares drawn here
instead.
"""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

from messages.run_folder import FIGURES
from swarm import children
from swarm.report.metrics import RunSeries

N_SHARES = 2
PAINTER_TIMEOUT_S = 120.0
PAINTER_NICE = 10          # added to the painter's niceness (os.nice)


def _paint(k: int, rs: RunSeries, out: Path, title: str) -> None:
    from swarm.report.plots import draw_share
    draw_share(k, rs, out, title)


def _painter(conn) -> None:
    """A painter's life: matplotlib imported, then one run's figures; sends the shares
    it drew."""
    # Below the run in the scheduler's eyes: the import overlaps the run on a core its
    # log writer shares (and a distributed run's companions), and must not take their
    # time; once the run is over, nothing else wants the cores.
    os.nice(PAINTER_NICE)
    import swarm.report.plots  # noqa: F401 - the import is the point: it overlaps the run
    job = conn.recv()
    if job is None:
        return
    rs, out, title = job
    # The second share in a fork of this process (single-threaded, matplotlib loaded):
    # forked here, not by the fork server, so it need not import matplotlib again.
    # (os.fork: multiprocessing lets no daemonic process have children.)
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            _paint(1, rs, out, title)
            code = 0
        finally:
            os._exit(code)
    drawn = []
    try:
        _paint(0, rs, out, title)
        drawn.append(0)
    finally:
        if _reaped(pid, PAINTER_TIMEOUT_S) == 0:
            drawn.append(1)
        conn.send(drawn)


def _reaped(pid: int, timeout_s: float) -> int | None:
    """The exit code of child ``pid`` within ``timeout_s`` (None: killed, still running)."""
    deadline = time.monotonic() + timeout_s
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None
        time.sleep(0.005)


class Painter:
    """One run's figure painter, started before the run's series exist (``start``) and
    given them once (``draw``). Where the platform has no fork server, ``draw`` paints
    in this process."""

    def __init__(self) -> None:
        self._conn: Any = None
        self._process: Any = None
        self._starting: Any = None

    def start(self) -> Painter:
        """Start it (without waiting for the fork server: children.start_soon)."""
        ctx = children.context()
        if ctx is None or self._process is not None:
            return self
        self._conn, theirs = ctx.Pipe()
        self._process = ctx.Process(target=_painter, args=(theirs,), daemon=True,
                                    name="figure painter")
        self._starting = children.start_soon(self._process, closing=(theirs,))
        return self

    def draw(self, rs: RunSeries, out: Path, title: str) -> list[Path]:
        """Every figure of ``rs`` into ``out``; the painter is done after it."""
        out = Path(out)
        self.start()
        drawn: list[int] = []
        if self._process is not None:
            try:
                self._starting.wait(PAINTER_TIMEOUT_S)
                self._conn.send((rs, out, title))
                if self._conn.poll(PAINTER_TIMEOUT_S):
                    drawn = self._conn.recv()
            except (EOFError, OSError, RuntimeError):  # it died or never started: what it
                pass                                    # did not draw is drawn here
            self.close()
        for k in range(N_SHARES):
            if k not in drawn:
                _paint(k, rs, out, title)
        return [out / n for n in FIGURES]

    def close(self) -> None:
        """Stop the painter (without drawing, if ``draw`` was never called)."""
        if self._process is None:
            return
        try:
            self._conn.send(None)
        except OSError:
            pass
        self._conn.close()
        try:
            self._starting.wait(PAINTER_TIMEOUT_S)
        except RuntimeError:
            self._process = None
            return
        self._process.join(5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()
        self._process = None


def write_figures(rs: RunSeries, out: Path, title: str, painter: Painter | None = None) -> list[Path]:
    """Every figure of ``rs`` into ``out``, by ``painter`` if one was started early."""
    return (painter or Painter()).draw(rs, out, title)
