"""No orphans, no lost data: formation-swarm (distributed) SIGKILLed mid-run leaves no
child behind (each exits within 5 s, found in /proc by the scenario path in its command
line) and every vehicle_K.tlog written so far reads to its last complete message, with
pymavlink's mavutil and with swarm.report.logs.frames (the last record may be torn, no more)."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from companion_support import REPO, swarm_id, write_scenario
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from swarm.report.logs import frames

KILL_AFTER_BYTES = 30_000       # each tlog this big: the SITL has flown a while


def _ours(marker: str) -> dict[int, str]:
    """pid -> command line of every live (non-zombie) process whose command line holds
    marker."""
    found = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if marker in cmdline and state not in ("Z", "X"):
            found[int(pid)] = cmdline
    return found


def _threads(pids) -> dict[int, list[str]]:
    """Each survivor's threads as name:state:kernel wait channel, so a failure says where
    it hangs (e.g. python:S:futex_wait_queue in a native call, or app-0 in Zenoh)."""
    out = {}
    for pid in pids:
        rows = []
        try:
            for tid in sorted(os.listdir(f"/proc/{pid}/task")):
                t = Path(f"/proc/{pid}/task/{tid}")
                state = (t / "stat").read_text().rsplit(")", 1)[1].split()[0]
                rows.append(f"{(t / 'comm').read_text().strip()}:{state}:"
                            f"{(t / 'wchan').read_text().strip() or '-'}")
        except OSError:
            rows.append("(gone)")
        out[pid] = rows
    return out


@pytest.fixture
def marker_cleanup():
    markers = []
    yield markers
    for m in markers:
        for pid in _ours(m):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _msgid(frame: bytes) -> int:
    return frame[7] | frame[8] << 8 | frame[9] << 16 if frame[0] == 0xFD else frame[5]


def _check_tlog(path: Path, mavutil_too: bool = True) -> tuple[int, int | None]:
    """(records by frames(), messages by mavutil); asserts every complete record parses
    and at most the last one is torn."""
    data = path.read_bytes()
    recs = list(frames(data))
    used = sum(8 + len(f) for _, f in recs)
    tail = data[used:]
    # What frames() left is one torn record at most: a time stamp and a frame prefix.
    assert len(tail) < 8 + 280, f"{path.name}: {len(tail)} unread bytes after {len(recs)} records"
    decoder = mav.MAVLink(None)
    stamps = []
    for stamp, f in recs:
        decoder.decode(bytearray(f))          # raises on a bad CRC or length
        stamps.append(stamp)
    assert stamps == sorted(stamps)
    if not mavutil_too:
        return len(recs), None
    m = mavutil.mavlink_connection(str(path), dialect="common")
    n = 0
    while m.recv_match(blocking=False) is not None:
        n += 1
    m.close()
    return len(recs), n


def test_sigkilled_launcher_leaves_no_child_and_readable_logs(tmp_path, marker_cleanup):
    scenario = write_scenario(tmp_path / f"sigkill_{swarm_id()}.toml", swarm_id(), [1, 2])
    marker = str(scenario)
    marker_cleanup.append(marker)
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    log = open(tmp_path / "launcher.log", "wb")
    launcher = subprocess.Popen([sys.executable, "-m", "swarm.cli", "run", marker,
                                 "--duration", "60", "--speedup", "2", "--out", str(out),
                                 "--quiet"], cwd=REPO, env=env, stdout=log,
                                stderr=subprocess.STDOUT)
    log.close()
    tlogs = [out / "vehicle_1.tlog", out / "vehicle_2.tlog"]
    try:
        deadline = time.monotonic() + 60.0
        while not all(p.exists() and p.stat().st_size > KILL_AFTER_BYTES for p in tlogs):
            assert launcher.poll() is None, (tmp_path / "launcher.log").read_text()
            assert time.monotonic() < deadline, "the run never wrote its tlogs"
            time.sleep(0.05)                    # polling interval, not a synchronisation
        children = _ours(marker)
        kinds = sorted("sitl" if "sitl.cli" in c else "companion" if "companion.cli" in c
                       else "launcher" for c in children.values())
        assert kinds == ["companion", "companion", "launcher", "sitl"], children
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(5.0)
        t_kill = time.monotonic()
        while (left := _ours(marker)) and time.monotonic() - t_kill < 5.0:
            time.sleep(0.02)
        gone_s = time.monotonic() - t_kill
        assert not left, (f"still running {gone_s:.1f} s after the launcher's SIGKILL: "
                          f"{left}; threads: {_threads(left)}")
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait(5.0)

    for p in tlogs:
        size = p.stat().st_size
        n_frames, n_mavutil = _check_tlog(p)
        assert n_frames > 300
        # Flushed as it goes, one write() per flush: a kill never tears a record.
        assert sum(8 + len(f) for _, f in frames(p.read_bytes())) == size
        # mavutil reads every complete record (it may skip the torn last one).
        assert n_mavutil == n_frames, (p.name, n_frames, n_mavutil)
        print(f"\n{p.name}: {size} bytes, {n_frames} records, mavutil {n_mavutil}; "
              f"children gone {gone_s:.2f} s after SIGKILL")

    # A process killed mid-write can leave a torn last record: cut the file anywhere and
    # both readers still read every complete record before the cut.
    data = tlogs[0].read_bytes()
    recs = list(frames(data))
    ends, pos = [], 0
    for _, f in recs:
        pos += 8 + len(f)
        ends.append(pos)
    rng = random.Random(5)
    for cut in [rng.randrange(1, len(data)) for _ in range(8)] + [ends[-1] - 1, ends[-1] - 9]:
        torn = tmp_path / "torn.tlog"
        torn.write_bytes(data[:cut])
        complete = sum(1 for e in ends if e <= cut)
        # pymavlink 2.4.50's mmap tlog reader raises AttributeError when the torn record
        # is the first of its message id in the file (init_arrays decodes it, gets None);
        # ours can't produce one (see below), so mavutil is asked only about the others.
        seen = {_msgid(f) for _, f in recs[:complete]}
        torn_id = _msgid(recs[complete][1]) if complete < len(recs) else None
        n_frames, n_mavutil = _check_tlog(torn, mavutil_too=torn_id is None or torn_id in seen
                                          or cut - (ends[complete - 1] if complete else 0) < 18)
        assert n_frames == complete and n_mavutil in (complete, None), \
            (cut, complete, n_frames, n_mavutil)
