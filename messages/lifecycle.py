"""How a child process of the launcher ends with it (a contract between processes).

formation-swarm starts formation-sitl and formation-companion processes. Each child asks
the kernel for SIGTERM when its parent dies (Linux PR_SET_PDEATHSIG) and also polls its
parent pid. The launcher passes its own pid in FORMATION_PARENT_PID, so a child whose
launcher died before the child reached prctl (it has already been re-parented, perhaps
to pid 1) still knows it is an orphan. Its SIGINT/SIGTERM handlers set a StopEvent
(``stop_on_signals``), which a burst of those signals cannot deadlock.

At its end, formation-sitl writes PACING_FILE in its --log-dir (sitl.host.PacingStats:
ticks, sim_s, wall_s, missed, miss_rate, lag_mean_s, lag_max_s, resets, load), from
which the launcher judges whether the simulation kept the pace asked of it.
"""
from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import threading
import time
from typing import Callable

from messages import run_folder

PARENT_PID_ENV = "FORMATION_PARENT_PID"
PACING_FILE = run_folder.SITL_PACING
PR_SET_PDEATHSIG = 1
STOP_WAKE_S = 0.1          # StopEvent.wait re-reads its flag at least this often


class StopEvent:
    """A process's stop request, set from SIGINT/SIGTERM handlers (``stop_on_signals``):
    ``is_set``, ``set`` and ``wait`` as threading.Event has them, but safe to set from a
    handler that interrupts another ``set`` or a ``wait`` of the same thread.

    Why not threading.Event: its lock is not re-entrant, and a Python signal handler runs
    in the main thread between two bytecodes of whatever it was doing. A second SIGTERM
    that lands while the first handler is inside ``Event.set`` (holding the lock) runs a
    handler that waits for that lock forever: a single-threaded process parked on a
    futex. That is what a child of a dying launcher gets: PR_SET_PDEATHSIG fires each time
    the thread the child counts as its parent exits and the child passes to another of
    the launcher's threads, so a multi-threaded launcher SIGKILLed sends a burst (1-4
    SIGTERMs in 5 tries with 40 threads, 1 in each of 3 with none). Seen in CI, reproduced:
    formation-sitl alive 5 s after its launcher's SIGKILL, py-spy showing four nested
    handlers in ``Event.set``. Here the lock is an RLock, so a nested ``set`` goes through.
    """

    def __init__(self) -> None:
        self._flag = False
        self._cond = threading.Condition(threading.RLock())

    def is_set(self) -> bool:
        return self._flag

    def set(self) -> None:
        with self._cond:
            self._flag = True
            self._cond.notify_all()

    def wait(self, timeout: float | None = None) -> bool:
        # In slices: a handler that runs in this thread after the flag was read and before
        # Condition.wait sleeps finds no waiter to wake, and is heard a slice later.
        end = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._flag:
                left = STOP_WAKE_S if end is None else min(STOP_WAKE_S, end - time.monotonic())
                if left <= 0:
                    break
                self._cond.wait(left)
            return self._flag


def stop_on_signals(signals=(signal.SIGINT, signal.SIGTERM)) -> StopEvent:
    """A StopEvent that ``signals`` set (main thread only, as signal.signal requires)."""
    stop = StopEvent()
    for sig in signals:
        signal.signal(sig, lambda *_: stop.set())
    return stop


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
    after 5 s (the cause, found later, was nested SIGTERM handlers in threading.Event.set:
    StopEvent). Before dying, faulthandler writes every thread's Python traceback to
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
