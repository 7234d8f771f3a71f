"""Where the launcher's helper processes come from: the lockstep tlog writer, the
figure painters and, for a large run, half of the log reading.

They used to be forked from the launcher itself. A fork copies one thread of a process
that may hold others (a distributed run's Zenoh sessions, a test runner's, OpenBLAS's),
with every lock those threads held at that instant held for ever in the child: a child
that then takes the same lock (malloc's, a logging handler's, the import lock) never
runs. They now come from multiprocessing's fork server, a fresh interpreter that is
spawned (fork + exec) and forks each child from its own single thread. It is started
at the top of a command (``start``), before any thread of ours, and imports what the
children run while the run flies, matplotlib among it: a figure painter forked from it
starts drawing at once, and the launcher never imports matplotlib at all.

Where the platform has no fork server (Windows), ``context`` is None and callers do the
work in their own process. As under multiprocessing's spawn method, each child imports
the main module again (as ``__mp_main__``): a script of a user's that calls
swarm.lockstep.run_lockstep or swarm.report.report keeps its work under
``if __name__ == "__main__":``.
"""
from __future__ import annotations

import multiprocessing
from typing import Any

# What the children run, imported once in the fork server rather than in each child.
PRELOAD = ["swarm.plots", "swarm.lockstep", "swarm.logs"]

# multiprocessing's ForkServerContext, which exists only where the platform has one.
_context: Any = None
_tried = False


def context() -> Any:
    """The fork-server context (its server started on first use), or None."""
    global _context, _tried
    if not _tried:
        _tried = True
        try:
            ctx = multiprocessing.get_context("forkserver")
        except ValueError:
            return None
        ctx.set_forkserver_preload(PRELOAD)
        _context = ctx
    return _context


def start() -> None:
    """Start the fork server now, so that its imports overlap the caller's work."""
    if context() is None:
        return
    from multiprocessing import forkserver
    forkserver.ensure_running()
