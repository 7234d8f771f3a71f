"""Field conditions on a running formation-sitl (real UDP sockets, pymavlink clients):
SIM_STATE on the ground station's link only, a SIM_GPS1_GLTCH PARAM_SET seen by the
companion's own fix supervision as a position jump and forgotten when it ends, and a
SIM_WIND PARAM_SET in VFR_HUD and the personality's wind message."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

from companion.fix import FixSupervisor, Origin
from messages.bus import FIX_OK, FIX_POSITION_JUMP
from tests.sitl_support import vehicles  # noqa: F401 - the fixture

pytestmark = pytest.mark.timeout(60)
SYSID = 3
T = (SYSID, 1)
GLITCH_M = 30.0
DEG_PER_M_NORTH = 1.0 / 111_200.0       # near 47.4 deg N (to 0.2 %)


def _param(client, name: str, value: float):
    if client.peer is None:          # it answers whoever it streams to: hear it first
        client.wait("HEARTBEAT", 3.0)
    client.send(mav.MAVLink_param_set_message(*T, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
    return client.wait("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == name)


def test_sim_state_is_on_the_gcs_link_only(vehicles):  # noqa: F811
    _, comp, gcs = vehicles(speedup=5.0, sysid=SYSID)
    s = gcs.wait("SIM_STATE", 3.0)
    assert abs(s.lat_int * 1e-7 - 47.397742) < 0.01
    assert not [m for m in comp.collect_for(1.0) if m.get_type() == "SIM_STATE"]
    # Nor can the companion ask for it.
    ack = comp.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_SIM_STATE, 100000,
                       target=T)
    assert ack.result == mav.MAV_RESULT_DENIED


def test_a_glitch_is_refused_by_the_fix_supervision_and_forgotten_after(vehicles):  # noqa: F811
    _, comp, gcs = vehicles(speedup=5.0, sysid=SYSID)
    sup = FixSupervisor(Origin(47.397742, 8.545594, 0.0))
    st = comp.wait("SYSTEM_TIME", 3.0)
    sup.on_system_time(st.time_unix_usec, st.time_boot_ms, st.time_unix_usec / 1e6)

    def feed(n: int) -> list[str]:
        states = []
        for _ in range(n):
            m = comp.wait("GLOBAL_POSITION_INT", 3.0)
            sup.on_global_position(m.time_boot_ms, m.lat, m.lon, m.alt, m.vx, m.vy, m.vz, 0.0)
            states.append(sup.state)
        return states

    assert feed(20)[-1] == FIX_OK
    got = _param(gcs, "SIM_GPS1_GLTCH_X", GLITCH_M * DEG_PER_M_NORTH)
    assert got.param_value == pytest.approx(GLITCH_M * DEG_PER_M_NORTH, rel=1e-6)
    # 30 m is beyond EK3_GLITCH_RAD (25 m): the EKF resets to it, a step the
    # supervision refuses (within its 1 s confirmation: 50 fixes at 50 Hz).
    during = feed(25)
    assert FIX_POSITION_JUMP in during and during[-1] == FIX_POSITION_JUMP
    _param(gcs, "SIM_GPS1_GLTCH_X", 0.0)
    after = feed(30)
    assert after[-1] == FIX_OK and sup.counters["fix_jumps"] == 1


def test_a_wind_change_shows_in_vfr_hud_and_wind_cov(vehicles):  # noqa: F811
    _, comp, gcs = vehicles(speedup=5.0, sysid=SYSID)
    hud = comp.wait("VFR_HUD", 3.0)
    assert hud.groundspeed == pytest.approx(hud.airspeed, abs=0.2)      # still air
    _param(gcs, "SIM_WIND_SPD", 8.0)
    _param(gcs, "SIM_WIND_DIR", 0.0)     # from the north: a headwind for a north heading
    w = gcs.wait("WIND_COV", 5.0, cond=lambda m: m.wind_x < -7.9)
    assert (w.wind_x, w.wind_y) == (pytest.approx(-8.0, abs=1e-3), pytest.approx(0.0, abs=1e-3))
    # The autopilot holds airspeed: the ground speed drops by the headwind.
    hud = comp.wait("VFR_HUD", 10.0, cond=lambda m: m.airspeed - m.groundspeed > 7.0)
    assert hud.airspeed - hud.groundspeed == pytest.approx(8.0, abs=1.0)
    assert math.isfinite(hud.airspeed)


def test_ardupilot_reports_a_wind_change_as_wind(tmp_path):
    # ArduPlane's WIND (ardupilotmega.xml): the direction it blows FROM, the speed.
    import socket

    from pymavlink.dialects.v20 import ardupilotmega as apm

    from tests.sitl_support import Client, ThreadedVehicles, one_vehicle
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    comp = Client()
    v = ThreadedVehicles(one_vehicle(SYSID, comp.port, sock.getsockname()[1]), 5.0,
                         firmware="ardupilot")
    try:
        parser = apm.MAVLink(None)
        parser.robust_parsing = True

        def wind_until(cond, wall_s=10.0):
            import time
            deadline = time.monotonic() + wall_s
            while time.monotonic() < deadline:
                try:
                    data, addr = sock.recvfrom(4096)
                except TimeoutError:
                    continue
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "WIND" and cond(m):
                        return m, addr
            raise AssertionError("no such WIND")

        _, addr = wind_until(lambda m: m.speed == 0.0)
        for name, value in (("SIM_WIND_SPD", 6.0), ("SIM_WIND_DIR", 270.0)):
            sock.sendto(mav.MAVLink_param_set_message(*T, name.encode(), value,
                                                      mav.MAV_PARAM_TYPE_REAL32).pack(parser), addr)
        w, _ = wind_until(lambda m: abs(m.speed - 6.0) < 1e-3)
        assert w.direction == pytest.approx(270.0, abs=0.01) and w.speed_z == 0.0
    finally:
        v.stop()
        comp.close()
        sock.close()
