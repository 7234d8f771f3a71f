"""The formation sortie (configs/paper_v5_sortie.toml) flown in lockstep, ground to ground,
judged from its tlogs by an independent reader (pymavlink's mavutil, pymap3d), with the
numbers the scenario's design gives by hand: five PX4s at rest 8 m apart on their lanes,
airborne one by one, the V joined, the followers off one by one, every landing on its
lane's land point, disarmed, nobody crashed, no two aircraft within 3 m at any time,
and no companion setpoint before its aircraft was airborne and climbed out. Also the
sortie keys' refusals."""
from __future__ import annotations

import json
import socket

import numpy as np
import pymap3d
import pytest
from pymavlink import mavutil
from repo_support import REPO

from companion.sortie import SortieGate
from messages.config import ConfigError
from swarm.cli import main
from swarm.scenario import file as scenario_mod

pytestmark = pytest.mark.xdist_group("sortie")      # one flight for the module's tests

SCENARIO = REPO / "configs" / "paper_v5_sortie.toml"
ORIGIN = (47.397742, 8.545594, 0.0)
# The design (the scenario's comments and missions/sortie_b<K>.waypoints): each lands
# northbound on its lane at N = 0, in this order, the tail of each arm first.
LAND_E_M = {5: 16.0, 3: 8.0, 4: 0.0, 2: -8.0, 1: -16.0}
TAKEOFF_E_M = {1: 0.0, 2: -8.0, 3: 8.0, 4: -16.0, 5: 16.0}
TAKEOFF_AT_S = {1: 0.0, 2: 1.0, 3: 2.0, 4: 3.0, 5: 4.0}     # the ground station arms it
ENGAGE_HEIGHT_M = 20.0            # [companion] engage_height_m
PX4_MAIN_MODE_OFFBOARD = 6        # PX4 commander's px4_custom_mode main_mode, byte 2
ARMED = 128                       # MAV_MODE_FLAG_SAFETY_ARMED
STANDBY, EMERGENCY = 3, 6         # MAV_STATE (common.xml): PX4 disarmed; a crash


def _read(path):
    """(t s since the log's first record, N, E, height above home m) of every
    GLOBAL_POSITION_INT, and (t, main mode, armed, system_status) of every HEARTBEAT."""
    log = mavutil.mavlink_connection(str(path))
    pos, hb, t0 = [], [], None
    while (m := log.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"])) is not None:
        t0 = m._timestamp if t0 is None else t0
        t = m._timestamp - t0
        if m.get_type() == "HEARTBEAT":
            hb.append((t, (m.custom_mode >> 16) & 0xFF, bool(m.base_mode & ARMED), m.system_status))
        else:
            n, e, _ = pymap3d.geodetic2ned(m.lat / 1e7, m.lon / 1e7, m.alt / 1000, *ORIGIN)
            pos.append((t, n, e, m.relative_alt / 1000))
    log.close()
    return np.array(pos), hb


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    out = tmp_path_factory.mktemp("sortie") / "run"
    # B1, the last, touches down about 235 s in and has rolled out by 245 s.
    code = main(["run", str(SCENARIO), "--lockstep", "--out", str(out), "--quiet",
                 "--duration", "250"])
    return code, out, {s: _read(out / f"vehicle_{s}.tlog") for s in range(1, 6)}


def test_the_sortie_passes_its_acceptance(flown):
    code, out, _ = flown
    assert code == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["passed"] and m["crashes"] == {}
    assert m["acceptance"]["until_s"] == 100.0


def test_they_start_parked_and_take_off_one_by_one(flown):
    _, _, logs = flown
    off = {}
    for s, (pos, hb) in logs.items():
        t, n, e, h = pos.T
        assert abs(n[0]) < 0.05 and abs(e[0] - TAKEOFF_E_M[s]) < 0.05 and abs(h[0]) < 0.05
        assert all(not armed for tt, _, armed, _ in hb if tt < TAKEOFF_AT_S[s])  # disarmed
        off[s] = t[np.argmax(h > 1.0)]
    order = sorted(off, key=off.get)
    assert order == [1, 2, 3, 4, 5]
    assert all(off[b] - off[a] > 0.5 for a, b in zip(order, order[1:]))   # 1 s apart


def test_no_companion_setpoint_before_its_aircraft_is_airborne_and_climbed_out(flown):
    _, out, logs = flown
    journal = json.loads((out / "sortie.json").read_text())
    for s in (2, 3, 4, 5):
        pos, hb = logs[s]
        t, _, _, h = pos.T
        climbed = t[np.argmax(h >= ENGAGE_HEIGHT_M)]
        offboard = [tt for tt, main_mode, _, _ in hb if main_mode == PX4_MAIN_MODE_OFFBOARD]
        # OFFBOARD is entered only with a live stream (PX4's rule): the first HEARTBEAT
        # in it comes after the first setpoint, and that after the climb-out.
        assert offboard and offboard[0] >= climbed
        assert journal[str(s)]["first_setpoint_s"] >= climbed - 0.05      # 25 Hz fixes
        # Released at its land_at_s; never OFFBOARD after.
        assert journal[str(s)]["released_s"] == journal[str(s)]["land_start_s"]
        assert all(tt <= journal[str(s)]["released_s"] + 1.0 for tt in offboard)
    assert "first_setpoint_s" not in journal["1"]             # its autopilot flies B1


def test_each_lands_in_turn_on_its_point_and_disarms(flown):
    _, _, logs = flown
    down = {}
    for s, (pos, hb) in logs.items():
        t, n, e, h = pos.T
        last_up = np.flatnonzero(h > 1.0)[-1]
        k = last_up + np.argmax(h[last_up:] < 0.05)           # the wheels on the ground
        down[s] = t[k]
        # Within 10 m of the land point along the runway (north) and 3 m across.
        assert abs(n[k]) <= 10.0 and abs(e[k] - LAND_E_M[s]) <= 3.0, (s, n[k], e[k])
        _, _, armed, status = hb[-1]
        assert not armed and status == STANDBY                # disarmed, on the ground
        assert all(st != EMERGENCY for *_, st in hb)
    order = sorted(down, key=down.get)
    assert order == list(LAND_E_M)
    assert all(down[b] - down[a] > 10.0 for a, b in zip(order, order[1:]))


def test_no_two_aircraft_within_3_m_at_any_time_on_the_ground_too(flown):
    _, _, logs = flown
    # Lockstep logs every vehicle's fix at the same instants (25 Hz): compare by index.
    m = min(len(p) for p, _ in logs.values())
    xyz = {s: np.column_stack([p[:m, 1], p[:m, 2], p[:m, 3]]) for s, (p, _) in logs.items()}
    closest = min(np.min(np.linalg.norm(xyz[a] - xyz[b], axis=1))
                  for a in xyz for b in xyz if a < b)
    assert closest >= 3.0


@pytest.mark.parametrize("edit, words", [
    (('land_at_s = 100.0', 'land_at_s = 3.0'), ["vehicles[4].land_at_s = 3", "after takeoff_at_s"]),
    (('mission_file = "missions/sortie_b2.waypoints"\n', ''),
     ["vehicles[1].start = \"ground\"", "expected a mission_file"]),
    (('start = "ground"\nrunway_ne_m = [[0.0, -8.0], [400.0, -8.0]]\n',
      'pos_ned_m = [0.0, -8.0, -30.0]\nvel_body_mps = [15.0, 0.0, 0.0]\n'),
     ["vehicles[1].land_at_s", "applies to start = \"ground\" only"]),
    (('until_s = 100.0', 'until_s = 10.0'), ["acceptance.until_s = 10", "after from_s"]),
])
def test_bad_sortie_keys_are_refused_naming_them(tmp_path, edit, words):
    text = SCENARIO.read_text()
    assert edit[0] in text
    p = tmp_path / "s.toml"
    p.write_text(text.replace(edit[0], edit[1], 1).replace(
        '"missions/', f'"{SCENARIO.parent / "missions"}/'))
    with pytest.raises(ConfigError) as e:
        scenario_mod.load(p)
    for w in words:
        assert w in str(e.value), str(e.value)


def test_the_gate_engages_in_the_air_climbed_out_and_releases_for_good():
    # Home 488 m AMSL, engage at 20 m, released 100 s after the first fix (at t = 5 s).
    gate = SortieGate(20.0, 488.0, 100.0)
    on_ground, takeoff, in_air, landing = 1, 3, 2, 4      # MAV_LANDED_STATE_*
    assert not gate.guiding(5.0, on_ground, 488.0)
    assert not gate.guiding(10.0, None, 520.0)           # no EXTENDED_SYS_STATE heard yet
    assert not gate.guiding(11.0, takeoff, 515.0)        # PX4's takeoff still running
    assert not gate.guiding(12.0, in_air, 507.9)         # ArduPlane: in the air, 19.9 m up
    assert gate.guiding(13.0, in_air, 508.0) and gate.engaged_s == 13.0
    assert gate.guiding(20.0, in_air, 495.0)             # engaged: a dip does not stop it
    assert gate.guiding(104.99, landing, 495.0)
    assert not gate.guiding(105.0, in_air, 520.0)        # 100 s after the first fix
    assert not gate.guiding(200.0, in_air, 520.0)


def test_a_companion_process_holds_until_its_vehicle_is_up_over_real_udp(tmp_path):
    """B2 parked on a runway in a formation-sitl process (4x), its companion in process
    (tests see every setpoint): nothing sent while it sits on the ground hearing ON_GROUND,
    nor through PX4's takeoff; the first setpoint once it says IN_AIR 15 m up, and then
    OFFBOARD taken. B1 flies 100 m up, its companion a process of its own."""
    from companion_support import Processes, free_port, swarm_id, wait_for, write_scenario
    from inproc_companion import InProc
    from pymavlink.dialects.v20 import common as mav

    procs, swarm = Processes(tmp_path), swarm_id()
    gcs = _Gcs()
    zport = {1: free_port(), 2: free_port()}
    path = tmp_path / "s.toml"

    def write(ports=None):
        write_scenario(path, swarm, [1, 2], ports, gcs.port, {"engage_height_m": 15.0})
        text = path.read_text().replace('name = "B2"\n', 'name = "B2"\nstart = "ground"\n'
                                        'runway_ne_m = [[0.0, 95.0], [400.0, 95.0]]\n')
        path.write_text(text)
        return path

    b2 = InProc(write(), 2, zport[2], [zport[1]])
    try:
        b2.node.sortie = b2.scenario.sortie_gate(2)
        assert b2.node.sortie is not None and b2.node.sortie.engage_height_m == 15.0
        ports = {1: free_port(socket.SOCK_DGRAM), 2: b2.link.sock.getsockname()[1]}
        write(ports)
        procs.companion(1, path, ports[1], zport[1], [zport[2]])
        sitl = procs.sitl(path, speedup=4.0)
        gate = b2.node.sortie

        def step():
            b2.node.step(0.002)
            gcs.poll()
            assert sitl.poll() is None, procs.logs()

        # 10 s of its own fixes on the ground, ON_GROUND heard: no setpoint.
        wait_for(lambda: gate.start_s is not None and b2.link.landed_state == 1
                 and b2.node.own_time_s - gate.start_s > 10.0, 30.0, "10 s on the ground", step)
        assert b2.link.last_setpoint_ned_mps2 is None and gate.engaged_s is None
        # The ground station: PX4's Takeoff to 30 m above home, then arm (arming starts it).
        gcs.command(2, mav.MAV_CMD_NAV_TAKEOFF, alt=30.0)
        gcs.command(2, mav.MAV_CMD_COMPONENT_ARM_DISARM, p1=1.0)
        wait_for(lambda: b2.link.last_setpoint_ned_mps2 is not None, 40.0, "a setpoint", step)
        assert b2.link.landed_state == 2                         # IN_AIR
        h = -gcs.pos[2][2]                                       # GLOBAL_POSITION_INT, ~5 Hz
        assert h >= 15.0 - 1.0, h
        assert gate.engaged_s is not None
        wait_for(lambda: gcs.offboard(2), 20.0, "OFFBOARD", step)
    finally:
        b2.close()
        gcs.close()
        procs.stop_all()


class _Gcs:
    """A ground station on the SITL's GCS port: B2's position and mode, and commands."""

    def __init__(self):
        from pymavlink.dialects.v20 import common as mav
        self.mavmod = mav
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.mav = mav.MAVLink(None, 255, mav.MAV_COMP_ID_MISSIONPLANNER)
        self.mav.robust_parsing = True
        self.addr, self.pos, self.main_mode = {}, {}, {}

    def poll(self):
        mav = self.mavmod
        while True:
            try:
                data, addr = self.sock.recvfrom(4096)
            except BlockingIOError:
                return
            for m in self.mav.parse_buffer(data) or []:
                if isinstance(m, (mav.MAVLink_bad_data, mav.MAVLink_unknown)):
                    continue
                k = m.get_srcSystem()
                self.addr[k] = addr
                if m.get_type() == "GLOBAL_POSITION_INT":
                    self.pos[k] = pymap3d.geodetic2ned(m.lat / 1e7, m.lon / 1e7, m.alt / 1000,
                                                       *ORIGIN)
                elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    self.main_mode[k] = (m.custom_mode >> 16) & 0xFF

    def offboard(self, k):
        self.poll()
        return self.main_mode.get(k) == PX4_MAIN_MODE_OFFBOARD

    def command(self, k, command, p1=0.0, alt=0.0):
        msg = self.mavmod.MAVLink_command_long_message(k, 1, command, 0, p1, 0, 0, 0, 0, 0, alt)
        self.sock.sendto(msg.pack(self.mav), self.addr[k])

    def close(self):
        self.sock.close()
