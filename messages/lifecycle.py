"""How a child process of the launcher ends with it (a contract between processes).

formation-swarm starts formation-sitl and formation-companion processes. Each child asks
the kernel for SIGTERM when its parent dies (Linux PR_SET_PDEATHSIG) and also polls its
parent pid. The launcher passes its own pid in FORMATION_PARENT_PID, so a child whose
launcher died before the child reached prctl (it has already been re-parented, perhaps
to pid 1) still knows it is an orphan.

At its end, formation-sitl writes PACING_FILE in its --log-dir (sitl.host.PacingStats:
ticks, sim_s, wall_s, missed, miss_rate, lag_mean_s, lag_max_s, resets, load), from
which the launcher judges whether the simulation kept the pace asked of it.
"""
from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
from typing import Callable

PARENT_PID_ENV = "FORMATION_PARENT_PID"
PACING_FILE = "sitl_pacing.json"
PR_SET_PDEATHSIG = 1


def die_with_parent() -> Callable[[], bool]:
    """Arm the death signal; return a poll that is True once the parent has gone."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the poll below still works
        pass
    expected = os.environ.get(PARENT_PID_ENV)
    if expected is not None and expected.isdigit():
        parent = int(expected)
        return lambda: os.getppid() != parent
    parent = os.getppid()
    # Started by hand from a shell that is pid 1 (a container): nothing to watch.
    return lambda: parent != 1 and os.getppid() != parent


class LoopWatchdog:
    """Ends the process from the kernel when its loop stops coming back.

    ``kick()`` every loop turn re-arms ``signal.alarm``; if no kick comes for
    ``timeout_s``, SIGALRM's default action ends the process. That works even while a
    native call holds the GIL or waits forever on a lock, where a Python handler (our
    SIGTERM) or a Python timer thread would never run. Seen in a loaded CI run: a
    companion whose launcher was SIGKILLed, its main thread parked on a futex, alive
    after 5 s. Before dying, faulthandler writes every thread's Python traceback to
    stderr, so the log says where it hung. ``deadline(s)`` arms a last one, for the
    close. One per process (there is one alarm); Unix only. A supervisor (systemd
    ``Restart=on-failure``, the launcher) sees the death by SIGALRM and can restart.
    """

    def __init__(self, timeout_s: int):
        if timeout_s < 1:
            raise ValueError(f"watchdog timeout {timeout_s}: expected whole seconds >= 1")
        self.timeout_s = int(timeout_s)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
        # Dump, then chain to the default action (terminate).
        faulthandler.register(signal.SIGALRM, all_threads=True, chain=True)

    def kick(self) -> None:
        signal.alarm(self.timeout_s)

    def deadline(self, seconds: int) -> None:
        signal.alarm(max(1, int(seconds)))
