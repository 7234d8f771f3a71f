"""messages.lifecycle.LoopWatchdog in a child process: a loop that stops kicking it is
ended by SIGALRM within its timeout, with every thread's traceback on stderr, even while
the main thread is parked in a native wait; a loop that keeps kicking lives on."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

from companion_support import REPO

_CHILD = """
import threading, time
from messages.lifecycle import LoopWatchdog
w = LoopWatchdog(1)
t_end = time.monotonic() + {kick_s}
while time.monotonic() < t_end:      # a healthy loop: kicks every 50 ms
    w.kick()
    time.sleep(0.05)
print("loop done", flush=True)
lock = threading.Lock()
lock.acquire()
{after}
"""


def _run(kick_s: float, after: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", _CHILD.format(kick_s=kick_s, after=after)],
                       cwd=REPO, capture_output=True, text=True, timeout=20)
    return p, time.monotonic() - t0


def test_a_hung_loop_is_ended_by_sigalrm_with_tracebacks():
    # 1.5 s of kicks (longer than the 1 s timeout: kicking keeps it alive), then the
    # main thread waits forever on a lock it holds: a native futex wait.
    p, took_s = _run(1.5, "lock.acquire()")
    assert p.returncode == -signal.SIGALRM, (p.returncode, p.stderr)
    assert "loop done" in p.stdout
    assert "most recent call first" in p.stderr and "<string>" in p.stderr, p.stderr
    assert 1.5 + 0.9 < took_s < 1.5 + 5.0, took_s       # about one timeout after the last kick


def test_a_loop_that_ends_normally_is_not_killed():
    p, _ = _run(1.5, "w.deadline(5)")
    assert p.returncode == 0, p.stderr
