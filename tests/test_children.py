"""swarm.children: the launcher's helpers come from the fork server, so a lock held by
another thread of the launcher at the moment a helper starts is not held in the helper.

Forked from this process, the child below would inherit LOCK taken and wait for ever
(a thread that no longer exists there holds it): the deadlock a fork of a threaded
process risks with malloc's, logging's or any library's lock.
"""
from __future__ import annotations

import os
import threading

from swarm import children

LOCK = threading.Lock()


def _take_the_lock(queue) -> None:
    with LOCK:
        queue.put((os.getpid(), os.getppid()))


def test_a_lock_another_thread_holds_is_free_in_a_helper():
    ctx = children.context()
    assert ctx is not None                      # Linux: the fork server is there
    held, release = threading.Event(), threading.Event()

    def holder():
        with LOCK:
            held.set()
            release.wait(30.0)

    t = threading.Thread(target=holder, daemon=True)
    t.start()
    assert held.wait(10.0)
    queue = ctx.SimpleQueue()
    child = ctx.Process(target=_take_the_lock, args=(queue,), daemon=True)
    try:
        child.start()
        child.join(60.0)
        assert child.exitcode == 0, "the helper never took the lock this process holds"
        pid, parent = queue.get()
        assert parent != os.getpid()            # forked by the server, not by us
    finally:
        release.set()
        t.join(5.0)
        if child.is_alive():
            child.kill()


def test_a_log_writer_that_cannot_start_fails_the_run_with_a_reason(tmp_path, monkeypatch):
    """The lockstep starts its log writer without waiting for the fork server; if the
    writer never starts, the run says so instead of waiting on a pipe no one reads."""
    import pytest
    from repo_support import REPO

    from swarm.run.lockstep import run_lockstep
    from swarm.scenario import file as scenario_mod

    ctx = children.context()

    class Refused(ctx.Process):
        def start(self):
            raise OSError("no more processes")

    monkeypatch.setattr(ctx, "Process", Refused)
    sc = scenario_mod.load(REPO / "configs" / "paper_v5.toml")
    with pytest.raises(RuntimeError, match="log writer could not start: no more processes"):
        run_lockstep(sc, tmp_path, duration_s=30.0)


def test_the_log_writer_child_writes_the_bytes_the_run_would_write_itself(tmp_path, monkeypatch):
    """The writer gets logged ticks stacked 50 at a time down a pipe, from a fork server
    that loaded its kernels before it forked; where there is no fork server the run packs
    every tick itself. Both must be the same tlogs, byte for byte."""
    from repo_support import REPO

    from swarm.run.lockstep import run_lockstep
    from swarm.scenario import file as scenario_mod

    sc = scenario_mod.load(REPO / "configs" / "paper_v5.toml")
    run_lockstep(sc, tmp_path / "child", duration_s=8.0)
    monkeypatch.setattr(children, "context", lambda *a, **k: None)
    run_lockstep(sc, tmp_path / "here", duration_s=8.0)
    for s in sc.sysids:
        a = (tmp_path / "child" / f"vehicle_{s}.tlog").read_bytes()
        b = (tmp_path / "here" / f"vehicle_{s}.tlog").read_bytes()
        assert len(a) > 10_000 and a == b
