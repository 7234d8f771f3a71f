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


# messages.lifecycle.StopEvent, set by SIGTERM handlers (stop_on_signals). A dying
# multi-threaded launcher sends its children a burst of SIGTERMs (PR_SET_PDEATHSIG fires
# as each thread the child counts as its parent exits), and a handler that lands while
# another is inside threading.Event.set waits forever on a lock its own thread holds.

_NESTED = """
import signal
{make}
with stop._cond:                         # the lock an interrupted set() holds
    signal.raise_signal(signal.SIGTERM)  # its handler runs here, inside
print("set", stop.is_set(), flush=True)
"""
_STOP_ON_SIGNALS = "from messages.lifecycle import stop_on_signals\nstop = stop_on_signals()"
_THREADING_EVENT = ("import threading\nstop = threading.Event()\n"
                    "signal.signal(signal.SIGTERM, lambda *_: stop.set())")


def test_a_sigterm_handled_inside_set_does_not_deadlock():
    p = subprocess.run([sys.executable, "-c", _NESTED.format(make=_STOP_ON_SIGNALS)],
                       cwd=REPO, capture_output=True, text=True, timeout=20)
    assert p.returncode == 0 and "set True" in p.stdout, p.stderr


def test_threading_event_deadlocks_there_which_is_why():
    """The premise: the same with threading.Event never returns."""
    try:
        subprocess.run([sys.executable, "-c", _NESTED.format(make=_THREADING_EVENT)],
                       cwd=REPO, capture_output=True, text=True, timeout=3)
    except subprocess.TimeoutExpired:
        return
    raise AssertionError("threading.Event.set re-entered from a handler returned")


_BURST = """
import time
from messages.lifecycle import stop_on_signals
stop = stop_on_signals()
print("ready", flush=True)
while not stop.wait({timeout}):
    pass
print("stopped", flush=True)
"""


def test_a_burst_of_sigterms_ends_a_waiting_process():
    """200 SIGTERMs as fast as os.kill sends them, at a loop that waits on the event in
    1 ms slices and at one that waits for good (the router's ``stop.wait()``)."""
    for timeout in ("0.001", "None"):
        p = subprocess.Popen([sys.executable, "-c", _BURST.format(timeout=timeout)], cwd=REPO,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert p.stdout is not None and p.stdout.readline() == "ready\n"
            for _ in range(200):
                p.send_signal(signal.SIGTERM)
            out, err = p.communicate(timeout=10)
        finally:
            p.kill()
            p.wait()
        # The loop ended on the event; a SIGTERM still arriving once the interpreter has
        # put the default handlers back at exit ends it by the signal instead of 0.
        assert "stopped" in out and p.returncode in (0, -signal.SIGTERM), (timeout, p.returncode, err)


def test_stop_event_waits_times_out_and_wakes_like_threading_event():
    import threading

    from messages.lifecycle import StopEvent

    stop = StopEvent()
    t0 = time.monotonic()
    assert stop.wait(0.25) is False and time.monotonic() - t0 >= 0.25   # past several slices
    assert stop.wait(0) is False
    threading.Timer(0.05, stop.set).start()
    assert stop.wait() is True and stop.is_set()           # woken from another thread
    assert stop.wait(0) is True
