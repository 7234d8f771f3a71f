"""formation-companion as a program: a user mistake is one line and exit 2; SIGTERM and
the death of its parent end it, with its Zenoh session closed (peers see the token go)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys

import pytest
from companion_support import REPO, BusWatcher, Processes, free_port, swarm_id, wait_for, write_scenario

from companion.cli import UNSIGNED_WARNING


def _run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("args, needle", [
    (["--sysid", "9", "--config", "configs/paper_v5.toml"], "not a vehicle of this scenario"),
    (["--sysid", "1", "--config", "nope.toml"], "no such file"),
    (["--sysid", "1", "--config", "configs/paper_v5.toml", "--mavlink", "tcp:x:1"], "--mavlink"),
    (["--sysid", "1", "--config", "configs/paper_v5.toml", "--zenoh-config", "nope.json5"],
     "--zenoh-config"),
])
def test_user_mistakes_are_one_line_and_exit_2(args, needle):
    r = _run(*args)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_companion_table_names_the_key(tmp_path):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1], companion={"rate_hz": 0})
    r = _run("--sysid", "1", "--config", str(path))
    assert r.returncode == 2 and "rate_hz" in r.stderr and "Traceback" not in r.stderr


@pytest.fixture
def procs(tmp_path):
    p = Processes(tmp_path)
    yield p
    p.stop_all()


def test_sigterm_and_parent_death_end_it_cleanly(tmp_path, procs):
    swarm = swarm_id()
    path = write_scenario(tmp_path / "s.toml", swarm, [1, 2])
    z1, z2 = free_port(), free_port()
    watcher, child_pid = None, None
    try:
        comp = procs.companion(1, path, free_port(socket.SOCK_DGRAM), z1, [])
        # The second one runs under a throwaway parent that we kill.
        cmd = [sys.executable, "-m", "companion.cli", "--sysid", "2", "--config", str(path),
               "--mavlink", f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}", "--no-multicast",
               "--zenoh-listen", f"tcp/127.0.0.1:{z2}", "--zenoh-connect", f"tcp/127.0.0.1:{z1}"]
        parent = procs.start(["-c", f"import subprocess, sys, time\np = subprocess.Popen({cmd!r})\n"
                              "print(p.pid, flush=True)\np.wait()"], "parent")
        watcher = BusWatcher(swarm, [z1, z2])
        watcher.wait_status(1, lambda s: True, 20.0, "companion 1 running")
        watcher.wait_status(2, lambda s: True, 20.0, "companion 2 running")
        child_pid = int(open(parent.log_path).read().split()[0])

        comp.send_signal(signal.SIGTERM)
        assert comp.wait(10.0) == 0, procs.logs()
        assert "stopping" in open(comp.log_path).read()

        parent.kill()
        parent.wait(5.0)
        wait_for(lambda: not _alive(child_pid), 10.0, "the orphaned companion to exit")
    finally:
        if child_pid is not None and _alive(child_pid):
            os.kill(child_pid, signal.SIGKILL)
        if watcher is not None:
            watcher.close()


def test_bus_key_and_signing_key_together_is_one_line_exit_2(tmp_path):
    (tmp_path / "k").write_bytes(os.urandom(32))
    r = _run("--sysid", "1", "--config", "configs/paper_v5.toml", "--bus-key",
             str(tmp_path / "k"), "--signing-key", str(tmp_path / "k"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "--bus-key and --signing-key: expected one of them" in r.stderr


def test_unsigned_warns_once_at_start_and_its_status_says_so(tmp_path, procs):
    swarm = swarm_id()
    path = write_scenario(tmp_path / "s.toml", swarm, [1, 2])
    (tmp_path / "bus.key").write_bytes(os.urandom(32))
    z1, z2 = free_port(), free_port()
    watcher = None
    try:
        unsigned = procs.companion(1, path, free_port(socket.SOCK_DGRAM), z1, [])
        signed = procs.start(["-m", "companion.cli", "--sysid", "2", "--config", str(path),
                              "--mavlink", f"udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}",
                              "--no-multicast", "--zenoh-listen", f"tcp/127.0.0.1:{z2}",
                              "--bus-key", str(tmp_path / "bus.key")], "companion2")
        watcher = BusWatcher(swarm, [z1, z2])
        st1 = watcher.wait_status(1, lambda s: True, 20.0, "companion 1 running")
        st2 = watcher.wait_status(2, lambda s: True, 20.0, "companion 2 running")
        assert st1.counters["bus_signed"] == 0 and st2.counters["bus_signed"] == 1
        log1 = open(unsigned.log_path).read()
        log2 = open(signed.log_path).read()
        assert log1.count(UNSIGNED_WARNING) == 1, log1
        assert "[security] key_file" in UNSIGNED_WARNING and "--signing-key" in UNSIGNED_WARNING
        assert "steer this aircraft" in UNSIGNED_WARNING
        assert "UNSIGNED" in log1 and "WARNING" not in log2, log2
        assert "bus signed, autopilot link unsigned" in log2, log2
    finally:
        if watcher is not None:
            watcher.close()


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except FileNotFoundError:
        return False


def _thread_names(pid: int) -> list[str]:
    names = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/comm") as f:
            names.append(f.read().strip())
    return names


@pytest.mark.parametrize("user_runtime", [None, "(rx: (worker_threads: 2))"])
def test_zenoh_runs_on_one_worker_and_an_rx_pool_unless_the_user_says(
        tmp_path, procs, monkeypatch, user_runtime):
    """Zenoh's runtimes (threads named app-N, acc-N, tx-N, rx-N, net-N) are handed over to
    one 'app' worker by default, but for rx: a peer in a swarm of 3 keeps 3 rx workers,
    one for each other member that can go silent and one to go on hearing the rest
    (companion.bus_node); a ZENOH_RUNTIME of the user's own is left alone."""
    if user_runtime is None:
        monkeypatch.delenv("ZENOH_RUNTIME", raising=False)
    else:
        monkeypatch.setenv("ZENOH_RUNTIME", user_runtime)
    swarm = swarm_id()
    path = write_scenario(tmp_path / "s.toml", swarm, [1, 2, 3])
    z = free_port()
    comp = procs.companion(1, path, free_port(socket.SOCK_DGRAM), z, [])
    watcher = BusWatcher(swarm, [z])
    want_rx = ["rx-0", "rx-1", "rx-2"] if user_runtime is None else ["rx-0", "rx-1"]
    try:
        watcher.wait_status(1, lambda s: True, 20.0, "companion 1 running")
        # A runtime's threads start when its first task does (the rx pool's with the first
        # link's reader), which may be just after the first status went out.
        def zenoh_threads():
            return sorted(n for n in _thread_names(comp.pid)
                          if n.split("-")[0] in ("app", "acc", "tx", "rx", "net"))

        def rx_as_wanted():
            z = zenoh_threads()
            return z if [n for n in z if n.startswith("rx-")] == want_rx else None
        try:
            zenoh = wait_for(rx_as_wanted, 20.0, f"zenoh's threads {want_rx}")
        except AssertionError:
            zenoh = zenoh_threads()             # the asserts below show what is there
    finally:
        watcher.close()
    if user_runtime is None:
        # (app-N: the app runtime's blocking-task threads are named like its workers)
        assert {n.split("-")[0] for n in zenoh if not n.startswith("rx-")} == {"app"}, zenoh
    assert [n for n in zenoh if n.startswith("rx-")] == want_rx, zenoh
