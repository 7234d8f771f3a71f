"""Where the launcher's helper processes come from: the lockstep tlog writer, the
figure painters and, for a large run, half of the log reading.

They used to be forked from the launcher itself. A fork copies one thread of a process
that may hold others (a distributed run's Zenoh sessions, a test runner's, OpenBLAS's),
with every lock those threads held at that instant held for ever in the child: a child
that then takes the same lock (malloc's, a logging handler's, the import lock) never
runs. They now come from multiprocessing's fork server, a fresh interpreter that is
spawned (fork + exec) and forks each child from its own single thread. It is started
at the top of a command (``start``), before any thread of ours, and imports what the
children run (``PRELOAD``) while the launcher imports its own: a child cannot start
before that import ends, so the lockstep log writer's modules are preloaded and
matplotlib is not (its import would hold the log writer back by half a second); the
figure painter (swarm.report.figures) imports matplotlib itself, started early enough that
the import overlaps the run. The launcher never imports matplotlib at all.

Where the platform has no fork server (Windows), ``context`` is None and callers do the
work in their own process. As under multiprocessing's spawn method, each child imports
the main module again (as ``__mp_main__``): a script of a user's that calls
swarm.run.lockstep.run_lockstep or swarm.report.run_report.report keeps its work under
``if __name__ == "__main__":``.
"""
from __future__ import annotations

import multiprocessing
import threading
from typing import Any

# What the children run, imported once in the fork server rather than in each child:
# the lockstep log writer and the log reader, and the writer's compiled kernels loaded
# (swarm.warm_children: two thirds of a writer's CPU were numba's start in it). A
# command that draws at once, such as `report`, adds swarm.report.plots.
PRELOAD = ("swarm.run.lockstep", "swarm.report.logs", "swarm.warm_children")

# multiprocessing's ForkServerContext, which exists only where the platform has one.
_context: Any = None
_tried = False


def context(preload: tuple[str, ...] = PRELOAD) -> Any:
    """The fork-server context (its server started on first use), or None. ``preload``
    counts only on the first call, before the server starts."""
    global _context, _tried
    if not _tried:
        _tried = True
        try:
            ctx = multiprocessing.get_context("forkserver")
        except ValueError:
            return None
        ctx.set_forkserver_preload(list(preload))
        _context = ctx
    return _context


def in_process() -> None:
    """This process makes no children: callers do the work in it, as where there is no
    fork server (a campaign's worker, swarm.campaign.rows: one a core already)."""
    global _context, _tried
    _tried, _context = True, None


def start(preload: tuple[str, ...] = PRELOAD) -> None:
    """Start the fork server now, so that its imports overlap the caller's work."""
    if context(preload) is None:
        return
    from multiprocessing import forkserver
    forkserver.ensure_running()


class Starting:
    """A child of the fork server being started on a thread of its own (``start_soon``):
    the fork server answers only once its preload is imported, and the caller need not
    wait for that. ``wait`` returns once the child runs, or raises why it could not."""

    def __init__(self, process, closing=()):
        self.process = process
        self._closing = closing
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._start, name="child-start", daemon=True)
        self._thread.start()

    def _start(self) -> None:
        try:
            self.process.start()
        except BaseException as e:     # noqa: BLE001 - handed to wait(), not swallowed
            self._error = e
        finally:
            # The child has its copies of these (or never will): ours closed, so that a
            # writer to a pipe whose reader never started gets EPIPE, not a wait for ever.
            for conn in self._closing:
                conn.close()

    def wait(self, timeout_s: float | None = None) -> None:
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise RuntimeError(f"{self.process.name}: the fork server did not start it within "
                               f"{timeout_s} s")
        if self._error is not None:
            raise RuntimeError(f"{self.process.name} could not start: {self._error}") from self._error


def start_soon(process, closing=()) -> Starting:
    """Start ``process``, a Process of ``context()``, without waiting for the fork server.
    ``closing``: this process's copies of the child's ends of its pipes."""
    return Starting(process, closing)
