"""Helpers for the formation-sitl protocol tests: a pymavlink client on a real loopback
UDP socket, and a vehicle host running in a thread.

Ports are never fixed: the client binds 127.0.0.1:0 first and the vehicle is told to
stream to the port the kernel gave it, so runs never collide and no port can be taken
between choosing it and using it. Nothing here sleeps to synchronise; every wait is for a
message, with a deadline.
"""
from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mav

REPO = Path(__file__).resolve().parents[1]
AIRFRAME_TOML = REPO / "configs" / "airframes" / "paper_mav.toml"
AUTOPILOT_TOML = REPO / "configs" / "autopilot.toml"


class Client:
    """A MAVLink 2 peer on 127.0.0.1:<ephemeral>; learns the vehicle's address from the
    first datagram it gets, like a GCS listening on 14550."""

    def __init__(self, sysid: int = 245, compid: int = mav.MAV_COMP_ID_ONBOARD_COMPUTER,
                 signing_key: bytes | None = None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.port = self.sock.getsockname()[1]
        self.mav = mav.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 7
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.peer = None
        self.bad = 0                      # frames our parser refused (CRC, signature)

    def close(self) -> None:
        self.sock.close()

    def send(self, msg, addr=None) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sock.sendto(buf, addr or self.peer)

    def send_raw(self, data: bytes, addr=None) -> None:
        self.sock.sendto(data, addr or self.peer)

    def recv(self, timeout_s: float) -> list:
        self.sock.settimeout(max(timeout_s, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65536)
        except socket.timeout:
            return []
        self.peer = self.peer or addr
        out = []
        for m in self.mav.parse_buffer(data) or []:
            if isinstance(m, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                self.bad += 1
            else:
                out.append(m)
        return out

    def wait(self, mtype: str, timeout_s: float = 5.0, cond=None, collect=None):
        """The first message of type ``mtype`` (satisfying ``cond``) before the deadline;
        every message received meanwhile is appended to ``collect`` if given."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            for m in self.recv(left):
                if collect is not None:
                    collect.append(m)
                if m.get_type() == mtype and (cond is None or cond(m)):
                    return m
        raise AssertionError(f"no {mtype} within {timeout_s} s")

    def collect_for(self, wall_s: float) -> list:
        out = []
        deadline = time.monotonic() + wall_s
        while (left := deadline - time.monotonic()) > 0:
            out.extend(self.recv(left))
        return out

    def command(self, command: int, *params: float, target=(1, 1), timeout_s: float = 3.0):
        """COMMAND_LONG; returns its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mav.MAVLink_command_long_message(target[0], target[1], command, 0, *p))
        return self.wait("COMMAND_ACK", timeout_s, cond=lambda m: m.command == command)

    def setpoint(self, accel, target=(1, 1), mask=None, frame=None) -> None:
        from messages.mavlink_profile import SETPOINT_FRAME, SETPOINT_TYPE_MASK
        self.send(mav.MAVLink_set_position_target_local_ned_message(
            0, target[0], target[1], SETPOINT_FRAME if frame is None else frame,
            SETPOINT_TYPE_MASK if mask is None else mask, 0, 0, 0, 0, 0, 0,
            float(accel[0]), float(accel[1]), float(accel[2]), 0, 0))


def all_finite(msg) -> bool:
    """No float field of a received message is NaN or Inf."""
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        vals = v if isinstance(v, (list, tuple)) else [v]
        if any(isinstance(x, float) and not math.isfinite(x) for x in vals):
            return False
    return True


class ThreadedVehicles:
    """build_host(...) run in a daemon thread; ``stop()`` ends it and closes its sockets."""

    def __init__(self, spec, speedup: float = 1.0, **kwargs):
        from sitl.airframe import load_airframe
        from sitl.autopilot import load_autopilot
        from sitl.launch import build_host

        self.host = build_host(spec, load_airframe(AIRFRAME_TOML), load_autopilot(AUTOPILOT_TOML),
                               speedup=speedup, **kwargs)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        if not self.host.ready.wait(10.0):
            raise AssertionError("host did not start")

    def _run(self) -> None:
        try:
            self.host.run()
        except BaseException as e:  # noqa: BLE001 - surfaced by stop(), so a crash fails the test
            self.error = e

    @property
    def endpoints(self):
        return self.host.endpoints

    def stop(self) -> None:
        self.host.stop.set()
        self.thread.join(10.0)
        self.host.close()
        if self.error is not None:
            raise self.error


def one_vehicle(sysid: int = 1, companion_port: int | None = None, gcs_port: int | None = None,
                speed_mps: float = 15.0, armed: bool = True):
    """A ScenarioSpec of one vehicle 100 m above its home, heading north."""
    from sitl.scenario_file import single_vehicle
    spec = single_vehicle(sysid, 47.397742, 8.545594, 0.0, 100.0, 0.0, speed_mps)
    spec.vehicles[0].companion_port = companion_port
    spec.vehicles[0].gcs_port = gcs_port
    spec.vehicles[0].armed = armed
    spec.field.gps = "ideal"       # these tests' figures are of the plant's exact position
    return spec


@pytest.fixture
def vehicles():
    """make(speedup=1, sysid=3, armed=True, **build_host kwargs) -> (vehicle, companion
    client, gcs client); the companion client has already heard a HEARTBEAT."""
    made = []

    def make(speedup: float = 1.0, sysid: int = 3, armed: bool = True, **kwargs):
        comp = Client(signing_key=kwargs.pop("client_key", None))
        gcs = Client(sysid=255, compid=mav.MAV_COMP_ID_MISSIONPLANNER)
        made.append((comp, gcs))
        v = ThreadedVehicles(one_vehicle(sysid, comp.port, gcs.port, armed=armed), speedup,
                             **kwargs)
        made.append(v)
        comp.wait("HEARTBEAT", 5.0)
        return v, comp, gcs

    yield make
    for thing in reversed(made):
        if isinstance(thing, ThreadedVehicles):
            thing.stop()
        else:
            for c in thing:
                c.close()


def param_values(client: "Client", sysid: int, n: int, timeout_s: float = 10.0) -> dict[str, float]:
    """The vehicle's parameters as PARAM_REQUEST_LIST returns them, once n are in."""
    client.send(mav.MAVLink_param_request_list_message(sysid, 1))
    got: dict[str, float] = {}
    client.wait("PARAM_VALUE", timeout_s, cond=lambda m: got.update(
        {m.param_id: m.param_value}) or len(got) == n)
    return got
