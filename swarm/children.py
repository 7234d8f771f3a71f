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
figure painter (swarm.figures) imports matplotlib itself, started early enough that
the import overlaps the run. The launcher never imports matplotlib at all.

Where the platform has no fork server (Windows), ``context`` is None and callers do the
work in their own process. As under multiprocessing's spawn method, each child imports
the main module again (as ``__mp_main__``): a script of a user's that calls
swarm.lockstep.run_lockstep or swarm.report.report keeps its work under
``if __name__ == "__main__":``.
"""
from __future__ import annotations

import multiprocessing
from typing import Any

# What the children run, imported once in the fork server rather than in each child:
# the lockstep log writer and the log reader (a command that draws at once, such as
# `report`, adds swarm.plots).
PRELOAD = ("swarm.lockstep", "swarm.logs")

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


def start(preload: tuple[str, ...] = PRELOAD) -> None:
    """Start the fork server now, so that its imports overlap the caller's work."""
    if context(preload) is None:
        return
    from multiprocessing import forkserver
    forkserver.ensure_running()
