"""Hostile MAVLink datagrams (a seeded corpus) and a companion process flown by a fake
autopilot, for the fuzz tests. Every datagram is labelled with what it is, so a test can
say which counter must have seen it."""
from __future__ import annotations

import math
import random
import socket
import struct
import time
from dataclasses import dataclass

import pytest
from companion_support import BusWatcher, Processes, wait_for
from pymavlink.dialects.v20 import common as mav

from messages.bus import STATE_VERSION
from messages.mavlink_profile import SETPOINT_FRAME, SETPOINT_TYPE_MASK

HOSTILE_FLOATS = [math.nan, -math.nan, math.inf, -math.inf, 3.4028234663852886e38, -1e38,
                  1e30, 1e7, -1e7, 1e-45, -0.0, 101.0, 1e6 + 1]
# Kinds that hold no acceptable frame at all: each must move a drop counter.
INVALID_KINDS = ("random", "magic_junk", "flip", "truncate", "oversized", "unknown_msgid")
_MSG_IDS = sorted(mav.mavlink_map)


@dataclass
class Datagram:
    kind: str
    data: bytes


def frame_v2(msgid: int, payload: bytes, sysid: int, compid: int, seq: int = 0,
             incompat: int = 0, crc_extra: int | None = None, signature: bytes = b"") -> bytes:
    """A MAVLink 2 frame with a correct CRC around whatever payload (truncated or not)."""
    if crc_extra is None:
        crc_extra = mav.mavlink_map[msgid].crc_extra
    hdr = bytes([0xFD, len(payload), incompat, 0, seq & 0xFF, sysid, compid,
                 msgid & 0xFF, (msgid >> 8) & 0xFF, (msgid >> 16) & 0xFF])
    crc = mav.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([crc_extra]))
    return hdr + payload + struct.pack("<H", crc.crc) + signature


def frame_v1(msgid: int, payload: bytes, sysid: int, compid: int, seq: int = 0) -> bytes:
    hdr = bytes([0xFE, len(payload), seq & 0xFF, sysid, compid, msgid])
    crc = mav.x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([mav.mavlink_map[msgid].crc_extra]))
    return hdr + payload + struct.pack("<H", crc.crc)


def _packed(msg, sysid: int, compid: int) -> bytes:
    return bytes(msg.pack(mav.MAVLink(None, sysid, compid)))


def corpus(rng: random.Random, n: int, target: tuple[int, int], src: tuple[int, int],
           valid: list[bytes]) -> list[Datagram]:
    """n hostile datagrams: random bytes, junk after a magic byte, well-formed frames of
    every message id with random payloads (from random sources and from ``src``, the ids
    the receiver trusts), MAVLink 1 and signed-flag frames, single bit flips,
    truncations and extensions of ``valid`` frames, unknown message ids, oversized
    datagrams, commands and setpoints to ``target`` with hostile values, and frames for
    someone else."""
    out: list[Datagram] = []
    kinds = ["random", "magic_junk", "random_payload", "trusted_payload", "v1_payload",
             "signed", "flip", "truncate", "extend", "unknown_msgid", "oversized",
             "hostile_command", "hostile_setpoint", "wrong_target", "several"]
    weights = [10, 6, 20, 14, 4, 3, 8, 8, 4, 3, 1, 6, 6, 5, 2]
    for _ in range(n):
        kind = rng.choices(kinds, weights)[0]
        if kind == "random":
            data = rng.randbytes(rng.choice([1, 2, 3, 11, 12, rng.randrange(1, 600)]))
        elif kind == "magic_junk":
            data = rng.choice([b"\xfd", b"\xfe"]) + rng.randbytes(rng.randrange(0, 300))
        elif kind in ("random_payload", "trusted_payload"):
            msgid = rng.choice(_MSG_IDS)
            size = mav.mavlink_map[msgid].unpacker.size
            sysid, compid = src if kind == "trusted_payload" else (rng.randrange(256),
                                                                   rng.randrange(256))
            data = frame_v2(msgid, rng.randbytes(rng.randrange(1, size + 1)), sysid, compid,
                            rng.randrange(256))
        elif kind == "v1_payload":
            msgid = rng.choice([m for m in _MSG_IDS if m < 256])
            size = mav.mavlink_map[msgid].unpacker.size
            data = frame_v1(msgid, rng.randbytes(size), *src)
        elif kind == "signed":
            msgid = rng.choice(_MSG_IDS)
            size = mav.mavlink_map[msgid].unpacker.size
            data = frame_v2(msgid, rng.randbytes(rng.randrange(1, size + 1)), *src,
                            incompat=1, signature=rng.randbytes(13))
        elif kind == "flip":
            b = bytearray(rng.choice(valid))
            bit = rng.randrange(8 * len(b))
            b[bit // 8] ^= 1 << (bit % 8)
            data = bytes(b)
        elif kind == "truncate":
            v = rng.choice(valid)
            data = v[:rng.randrange(1, len(v))]
        elif kind == "extend":
            data = rng.choice(valid) + rng.randbytes(rng.randrange(1, 200))
        elif kind == "unknown_msgid":
            msgid = rng.choice([7, 60000, 0xFFFFFF, 13000])
            data = frame_v2(msgid, rng.randbytes(rng.randrange(1, 60)), *src, crc_extra=0)
        elif kind == "oversized":
            data = rng.choice([b"\xfd", b""]) + rng.randbytes(rng.choice([2049, 4096, 65000]))
        elif kind == "hostile_command":
            p = [rng.choice(HOSTILE_FLOATS + [0.0, 1.0, 6.0, 33.0]) for _ in range(7)]
            cmd = rng.choice([400, 176, 511, 512, 510, 520, 246, 31996, rng.randrange(65536)])
            data = _packed(mav.MAVLink_command_long_message(*target, cmd, rng.randrange(256), *p),
                           *src)
        elif kind == "hostile_setpoint":
            a = [rng.choice(HOSTILE_FLOATS + [1.0, -3.0]) for _ in range(3)]
            mask, frame = SETPOINT_TYPE_MASK, SETPOINT_FRAME
            if all(math.isfinite(x) and abs(x) < 50 for x in a) or rng.random() < 0.5:
                mask, frame = rng.choice([(SETPOINT_TYPE_MASK | 512, frame), (0, frame),
                                          (0x0DFF, frame), (mask, 8), (mask, 0), (0xFFFF, 7)])
            data = _packed(mav.MAVLink_set_position_target_local_ned_message(
                0, *target, frame, mask, *[rng.choice(HOSTILE_FLOATS) for _ in range(6)], *a,
                0.0, 0.0), *src)
        elif kind == "wrong_target":
            other = ((target[0] % 254) + 1, target[1]) if rng.random() < 0.5 else (target[0], 42)
            msg = rng.choice([
                mav.MAVLink_command_long_message(*other, 400, 0, 0, 21196, 0, 0, 0, 0, 0),
                mav.MAVLink_set_position_target_local_ned_message(
                    0, *other, SETPOINT_FRAME, SETPOINT_TYPE_MASK, 0, 0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0),
                mav.MAVLink_command_ack_message(176, 0, 0, 0, *other)])
            if msg.get_type() == "COMMAND_ACK":
                kind = "wrong_target_ack"       # the vehicle ignores ACKs: not counted as such
            data = _packed(msg, *src)
        else:  # several frames in one datagram, one of them cut short
            parts = [rng.choice(valid) for _ in range(rng.randrange(2, 6))]
            parts[rng.randrange(len(parts))] = parts[0][:5]
            data = b"".join(parts)
        out.append(Datagram(kind, data))
    return out


class Receiver:
    """A UDP socket whose every datagram is parsed and kept (the NaN check)."""

    def __init__(self, sock: socket.socket | None = None):
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.sock = sock
        self.mav = mav.MAVLink(None)
        self.mav.robust_parsing = True
        self.msgs: list = []
        self.bad = 0

    def drain(self) -> list:
        new = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:        # ICMP refused from an earlier send
                continue
            for m in self.mav.parse_buffer(data) or []:
                if isinstance(m, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                    self.bad += 1
                else:
                    new.append(m)
        self.msgs.extend(new)
        return new

    def close(self) -> None:
        self.sock.close()


def follow_target(sysid: int, seq: int, swarm_tag_: int, time_ms: int, pos, vel,
                  lat=473977420, lon=85455940, alt=100.0, caps=3, version=STATE_VERSION,
                  rates=(0.0, 0.0, 0.0), q=(0.0,) * 4, cov=(0.0,) * 3) -> bytes:
    """A bus state frame (messages.bus layout) built by hand, so it can carry anything."""
    m = mav.MAVLink(None, srcSystem=sysid, srcComponent=mav.MAV_COMP_ID_ONBOARD_COMPUTER)
    custom = (seq & 0xFFFFFFFF) | (version << 32) | (swarm_tag_ << 40)
    msg = m.follow_target_encode(time_ms, caps, lat, lon, alt, list(vel), list(pos), list(q),
                                 list(rates), list(cov), custom)
    return bytes(msg.pack(m))


def hostile_states(rng: random.Random, n: int, sysid: int, tag: int, seq0: int) -> list[bytes]:
    """Well-formed bus states with hostile values: NaN/Inf/huge floats in every field,
    wrong versions and tags, other sysids in the header, huge seqs, odd capabilities."""
    out = []
    for k in range(n):
        def f():
            return rng.choice(HOSTILE_FLOATS + [0.0, 15.0, -100.0, 1e5])
        which = rng.randrange(9)
        kw = {}
        tag_k = tag
        pos, vel = [0.0, 100.0, -100.0], [15.0, 0.0, 0.0]
        if which == 0:
            pos = [f(), f(), f()]
        elif which == 1:
            vel = [f(), f(), f()]
        elif which == 2:
            kw["alt"], kw["rates"] = f(), (f(), f(), f())
        elif which == 3:
            kw["q"], kw["cov"] = (f(), f(), f(), f()), (f(), f(), f())
        elif which == 4:
            kw["version"] = rng.choice([0, STATE_VERSION - 1, 255])
        elif which == 5:
            kw["caps"] = rng.choice([1, 2, 4, 15, 255])
        elif which == 6:
            kw["lat"], kw["lon"] = rng.choice([(2**31 - 1, 0), (0, -2**31), (900000001, 0)])
        elif which == 7:
            tag_k = tag ^ (1 << rng.randrange(24))
        out.append(follow_target(sysid if which != 8 else rng.choice([3, 77, 254]),
                                 seq0 + k if rng.random() < 0.7 else rng.randrange(2**32),
                                 tag_k, rng.choice([1000, 0, 2**63, 10**13]), pos, vel, **kw))
    return out


@pytest.fixture
def flown(tmp_path):
    """flown(sysid=1, sysids=(1,)) -> a FlownCompanion; all closed, their processes
    stopped, in teardown."""
    procs = Processes(tmp_path)
    made = []
    def make(sysid: int = 1, sysids=(1,)):
        c = FlownCompanion(tmp_path, procs, sysid, list(sysids))
        made.append(c)
        return c
    yield make
    for c in made:
        c.close()
    procs.stop_all()


class FlownCompanion:
    """formation-companion ``sysid`` of a scenario of ``sysids`` as a process, a
    FakeAutopilot streaming to it at ~50 Hz, and a bus watcher on its Zenoh endpoint.
    (The main leader commands on every own fix with no peers; a follower needs its
    leader's states on the bus.)"""

    def __init__(self, tmp_path, procs, sysid: int, sysids: list[int]):
        from companion_support import free_port, swarm_id, write_scenario

        from formation_testing.fake_autopilot import FakeAutopilot
        self.swarm = swarm_id()
        self.sysid = sysid
        self.path = write_scenario(tmp_path / "s.toml", self.swarm, sysids)
        self.port = free_port(socket.SOCK_DGRAM)
        self.zport = free_port()
        self.proc = procs.companion(sysid, self.path, self.port, self.zport, [])
        self.procs = procs
        self.fake = FakeAutopilot(sysid, ("127.0.0.1", self.port))
        self.watcher = BusWatcher(self.swarm, [self.zport])
        self.t_s = 1.0
        self._next_hb = 0.0
        self._next_fix = 0.0
        self.rx = Receiver(self.fake.sock)      # every datagram it sends the "vehicle"
        self.fake.sock.setblocking(False)

    def pump(self) -> None:
        """Be the vehicle: HEARTBEAT at 2 Hz, a fix every 20 ms (vehicle time runs with
        the wall), and read what the companion sent."""
        now = time.monotonic()
        if now >= self._next_hb:
            self._next_hb = now + 0.5
            self.fake.heartbeat()
        if now >= self._next_fix:
            self._next_fix = now + 0.02
            self.t_s += 0.02
            self.fake.fix(self.t_s, self.pos(self.t_s), [15.0, 0.0, 0.0])
        for m in self.rx.drain():
            if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self.fake.setpoints.append((time.perf_counter(), m))
            elif m.get_type() == "COMMAND_LONG":
                self.fake.commands.append(m)
                self.fake._ack(m)
        assert self.proc.poll() is None, self.procs.logs()
        time.sleep(0.001)                       # pacing of the pump only

    def pos(self, t_s: float) -> list[float]:
        from companion_support import PAPER_VEHICLES
        start = PAPER_VEHICLES[self.sysid][2]
        return [start[0] + 15.0 * t_s, start[1], start[2]]

    def setpoints_after(self, n: int, more: int, timeout_s: float):
        wait_for(lambda: len(self.fake.setpoints) >= n + more, timeout_s,
                   f"{more} more setpoints from the companion", self.pump)
        return [m for _, m in self.fake.setpoints[n:]]

    def status(self, cond, timeout_s: float, what: str, step=None):
        def check():
            st = self.watcher.status(self.sysid)
            return st if st is not None and cond(st) else None
        return wait_for(check, timeout_s, f"companion status: {what}", step or self.pump)

    def close(self) -> None:
        self.watcher.close()
        self.fake.close()
