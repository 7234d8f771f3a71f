"""Companions against a real formation-sitl process over loopback UDP: OFFBOARD taken,
setpoints flown (the vehicle's echo equals what was sent), the follower converging on its
slot; and leader loss with three companion processes (a hung leader replaced when its
state ages, a killed one when its liveliness token vanishes)."""
from __future__ import annotations

import math
import signal
import socket
import time

import numpy as np
import pytest
from companion_support import BusWatcher, Processes, free_port, swarm_id, wait_for, write_scenario
from inproc_companion import InProc
from pymavlink.dialects.v20 import common as mav

from companion.guidance import slot_vector
from messages.mavlink_profile import (
    SETPOINT_TYPE_MASK,
    decode_px4_custom_mode,
    is_offboard,
)


@pytest.fixture
def procs(tmp_path):
    p = Processes(tmp_path)
    yield p
    p.stop_all()


class Gcs:
    """A ground station on the vehicles' shared GCS port (bound first: no port race)."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mav.MAVLink(None, 255, mav.MAV_COMP_ID_MISSIONPLANNER)
        self.mav.robust_parsing = True
        self.addr: dict[int, tuple] = {}
        self.mode: dict[int, object] = {}
        self.lpn: dict[int, object] = {}
        self.echo: dict[int, list] = {}

    def poll(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except BlockingIOError:
                return
            for m in self.mav.parse_buffer(data) or []:
                if isinstance(m, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                    continue
                k, t = m.get_srcSystem(), m.get_type()
                self.addr[k] = addr
                if t == "HEARTBEAT":
                    self.mode[k] = decode_px4_custom_mode(m.custom_mode)
                elif t == "GLOBAL_POSITION_INT":
                    # Placed in the scenario frame with pymap3d: each vehicle's
                    # LOCAL_POSITION_NED is about its own origin.
                    import pymap3d
                    pos = pymap3d.geodetic2ned(m.lat / 1e7, m.lon / 1e7, m.alt / 1000,
                                               47.397742, 8.545594, 0.0)
                    self.lpn[k] = (np.array(pos), np.array([m.vx, m.vy, m.vz]) / 100)
                elif t == "POSITION_TARGET_LOCAL_NED":
                    self.echo.setdefault(k, []).append(m)

    def offboard(self, k: int) -> bool:
        self.poll()
        return k in self.mode and is_offboard(self.mode[k])

    def rate(self, k: int, msgid: int, hz: float) -> None:
        msg = mav.MAVLink_command_long_message(k, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               msgid, 1e6 / hz, 0, 0, 0, 0, 0)
        self.sock.sendto(msg.pack(self.mav), self.addr[k])

    def close(self) -> None:
        self.sock.close()


def _slot_error_m(gcs, scenario_graph, follower: int) -> float:
    """|p_F - (p_L - R(chi_L) s_slot)|: how far the follower is from its slot."""
    lead = scenario_graph.node(follower).leader
    (p_l, v_l), (p_f, _) = gcs.lpn[lead], gcs.lpn[follower]
    chi = math.atan2(v_l[1], v_l[0])
    c, s = math.cos(chi), math.sin(chi)
    sv = slot_vector(scenario_graph.node(follower).slot)
    s_ned = np.array([c * sv[0] - s * sv[1], s * sv[0] + c * sv[1], sv[2]])
    want = p_l - s_ned
    return float(np.linalg.norm(p_f - want))


def test_companion_flies_a_sitl_vehicle_in_offboard(tmp_path, procs):
    """B1's companion as a process, B2's in-process (so the test sees every setpoint it
    sends), both against one formation-sitl process at 4x real time."""
    swarm, gcs = swarm_id(), Gcs()
    zport = {1: free_port(), 2: free_port()}
    path = tmp_path / "s.toml"
    # B2's in-process companion binds first, so its port is known for the scenario.
    b2 = InProc(write_scenario(path, swarm, [1, 2]), 2, zport[2], [zport[1]])
    try:
        ports = {1: free_port(socket.SOCK_DGRAM), 2: b2.link.sock.getsockname()[1]}
        write_scenario(path, swarm, [1, 2], ports, gcs.port)
        procs.companion(1, path, ports[1], zport[1], [zport[2]])
        sitl = procs.sitl(path, speedup=4.0)
        sent: list[tuple] = []

        def step():
            b2.node.step(0.002)
            sp = b2.link.last_setpoint_ned_mps2
            if sp is not None and (not sent or sent[-1] != sp):
                sent.append(sp)
            gcs.poll()
            assert sitl.poll() is None, procs.logs()

        wait_for(lambda: gcs.offboard(1) and gcs.offboard(2), 30.0,
                 "both vehicles in OFFBOARD", step)
        for k in (1, 2):
            gcs.rate(k, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0)
            gcs.rate(k, mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 10.0)
        wait_for(lambda: 1 in gcs.lpn and 2 in gcs.lpn, 5.0, "positions", step)
        graph = b2.scenario.graph
        err0 = _slot_error_m(gcs, graph, 2)
        gcs.echo.clear()
        t_end = time.monotonic() + 6.0           # ~24 s of flight at 4x
        wait_for(lambda: time.monotonic() > t_end, 10.0, "the flight", step)
        err1 = _slot_error_m(gcs, graph, 2)
        echoes = [e for e in gcs.echo.get(2, []) if e.type_mask == SETPOINT_TYPE_MASK]
        assert len(echoes) >= 20
        recent = set(sent)
        matched = [e for e in echoes if (e.afx, e.afy, e.afz) in recent]
        # Every echo of the OFFBOARD setpoint is one the companion sent, bit for bit.
        assert len(matched) == len(echoes), ([(e.afx, e.afy, e.afz) for e in echoes[:3]], sent[-3:])
        assert b2.node.decision.leader_sysid == 1 and gcs.offboard(2)
        assert err1 < 0.5 * err0, (err0, err1)
        print(f"slot error {err0:.1f} m -> {err1:.1f} m, {len(echoes)} echoes matched")
    finally:
        b2.close()
        gcs.close()


def test_leader_loss_hung_then_killed(tmp_path, procs):
    """B1 <- B2 <- B4, one process each, one SITL. B2 hung (SIGSTOP, long lease): B4 moves
    to B1 once B2's state is max_state_age_s old. B2 killed: B4 moves at once (token)."""
    swarm, gcs = swarm_id(), Gcs()
    watcher = None
    try:
        sysids = [1, 2, 4]
        zport = {k: free_port() for k in sysids}
        ports = {k: free_port(socket.SOCK_DGRAM) for k in sysids}
        age_s = 0.5
        path = write_scenario(tmp_path / "s.toml", swarm, sysids, ports, gcs.port,
                              companion={"max_state_age_s": age_s, "liveliness_lease_s": 5.0})
        comp = {k: procs.companion(k, path, ports[k], zport[k],
                                   [zport[j] for j in sysids if j < k]) for k in sysids}
        procs.sitl(path, speedup=1.0)
        watcher = BusWatcher(swarm, list(zport.values()))

        def following(k, lead):
            return lambda s: s.leader_sysid == lead and s.counters["in_offboard"] == 1

        watcher.wait_status(4, following(4, 2), 30.0, "B4 following B2 in OFFBOARD")
        watcher.wait_status(2, following(2, 1), 5.0, "B2 following B1 in OFFBOARD")

        comp[2].send_signal(signal.SIGSTOP)       # hung: token stays for the 5 s lease
        t0 = time.monotonic()
        watcher.wait_status(4, lambda s: s.leader_sysid == 1, age_s + 1.0,
                            "B4 re-attached to B1 after B2's state aged")
        hung_s = time.monotonic() - t0

        comp[2].send_signal(signal.SIGCONT)
        watcher.wait_status(4, lambda s: s.leader_sysid == 2, 10.0, "B4 back on B2")
        comp[2].kill()
        t0 = time.monotonic()
        watcher.wait_status(4, lambda s: s.leader_sysid == 1, age_s + 1.0,
                            "B4 re-attached to B1 after B2 was killed")
        killed_s = time.monotonic() - t0
        assert watcher.status(4).counters["leader_switches"] >= 3
        print(f"re-attach after hang {hung_s:.2f} s, after kill {killed_s:.2f} s")
    finally:
        if watcher is not None:
            watcher.close()
        gcs.close()
