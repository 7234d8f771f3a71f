"""MAV_CMD_INJECT_FAILURE on a running formation-sitl over real loopback UDP (pymavlink
clients, and MAVSDK's failure plugin): refused unless SYS_FAILURE_EN is 1, as PX4
refuses it; GPS off and stuck seen in GPS_RAW_INT; the companion link off and back;
UNSUPPORTED for what is not injected and on the ardupilot personality, whose
SIM_GPS1_ENABLE does the same as GPS off.

Unit and type numbers are MAVLink's FAILURE_UNIT / FAILURE_TYPE enums; SYS_FAILURE_EN is
an INT32 sent bytewise (PX4's parameter encoding), so its value 1 is the float whose four
bytes are the int 1."""
from __future__ import annotations

import math
import socket
import struct

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, ThreadedVehicles, one_vehicle

from tests.sitl_support import vehicles  # noqa: F401 - the fixture

pytestmark = pytest.mark.timeout(60)
SYSID = 3
T = (SYSID, 1)
GPS, LINK = mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
OK, OFF, STUCK = mav.FAILURE_TYPE_OK, mav.FAILURE_TYPE_OFF, mav.FAILURE_TYPE_STUCK
INT_ONE_AS_FLOAT = struct.unpack("<f", struct.pack("<i", 1))[0]
M_PER_DEG_LAT = 111_200.0             # near 47.4 deg N (to 0.2 %)


def _inject(client: Client, unit: int, ftype: int, instance: int = 0) -> int:
    return client.command(mav.MAV_CMD_INJECT_FAILURE, unit, ftype, instance, target=T).result


def _enable(client: Client) -> None:
    client.send(mav.MAVLink_param_set_message(*T, b"SYS_FAILURE_EN", INT_ONE_AS_FLOAT,
                                              mav.MAV_PARAM_TYPE_INT32))
    p = client.wait("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "SYS_FAILURE_EN")
    assert p.param_type == mav.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", p.param_value))[0] == 1


def test_refused_until_sys_failure_en_then_gps_off_and_back(vehicles):  # noqa: F811
    _, comp, _ = vehicles(speedup=2.0, sysid=SYSID)
    comp.send(mav.MAVLink_param_request_read_message(*T, b"SYS_FAILURE_EN", -1))
    p = comp.wait("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "SYS_FAILURE_EN")
    assert (p.param_type, struct.unpack("<i", struct.pack("<f", p.param_value))[0]) == (
        mav.MAV_PARAM_TYPE_INT32, 0)                        # PX4's default: off
    assert _inject(comp, GPS, OFF) == mav.MAV_RESULT_DENIED
    assert comp.wait("GPS_RAW_INT", 3.0).fix_type >= mav.GPS_FIX_TYPE_3D_FIX   # untouched
    _enable(comp)
    assert _inject(comp, GPS, OFF) == mav.MAV_RESULT_ACCEPTED
    comp.wait("GPS_RAW_INT", 3.0, cond=lambda m: m.fix_type == mav.GPS_FIX_TYPE_NO_GPS)
    assert _inject(comp, GPS, OK) == mav.MAV_RESULT_ACCEPTED
    comp.wait("GPS_RAW_INT", 3.0, cond=lambda m: m.fix_type >= mav.GPS_FIX_TYPE_3D_FIX)


def _latest(client: Client, mtype: str, wall_s: float = 0.3):
    """The newest ``mtype`` among what arrives in ``wall_s`` (the queue drained first)."""
    got = [m for m in client.collect_for(wall_s) if m.get_type() == mtype]
    assert got, f"no {mtype} in {wall_s} s"
    return got[-1]


def test_gps_stuck_repeats_one_fix_freshly_stamped_while_the_aircraft_flies_on(vehicles):  # noqa: F811
    _, comp, gcs = vehicles(speedup=4.0, sysid=SYSID)
    _enable(comp)
    assert _inject(comp, GPS, STUCK) == mav.MAV_RESULT_ACCEPTED
    first = comp.wait("GPS_RAW_INT", 3.0)
    truth0 = _latest(gcs, "SIM_STATE")                      # the plant, not the estimate
    later = comp.wait("GPS_RAW_INT", 3.0, cond=lambda m: m.time_usec > first.time_usec + 2e6)
    truth1 = _latest(gcs, "SIM_STATE")
    # The aircraft flew north at about 15 m/s for 2 s and more (30 m) ...
    assert (truth1.lat_int - truth0.lat_int) * 1e-7 * M_PER_DEG_LAT > 25.0
    # ... and the receiver says the same place, at a fresh time, with the fix it had
    assert (later.lat, later.lon, later.alt) == (first.lat, first.lon, first.alt)
    assert later.fix_type >= mav.GPS_FIX_TYPE_3D_FIX
    assert _inject(comp, GPS, OK) == mav.MAV_RESULT_ACCEPTED
    moving = comp.wait("GPS_RAW_INT", 3.0, cond=lambda m: m.lat != first.lat)
    assert (moving.lat - first.lat) * 1e-7 * M_PER_DEG_LAT > 25.0


def test_companion_link_off_from_the_gcs_and_back(vehicles):  # noqa: F811
    v, comp, gcs = vehicles(speedup=2.0, sysid=SYSID)
    gcs.wait("HEARTBEAT", 3.0)
    _enable(gcs)
    # instance 0: every link but the one asking, so the GCS can undo it
    assert _inject(gcs, LINK, OFF) == mav.MAV_RESULT_ACCEPTED
    comp.collect_for(0.2)                                   # what was already on its way
    comp.send(mav.MAVLink_param_request_read_message(*T, b"SYS_FAILURE_EN", -1))
    assert comp.collect_for(1.0) == []                      # nothing out, nothing taken
    assert gcs.wait("HEARTBEAT", 3.0)                       # the GCS link still up
    c = v.endpoints[0].counters
    assert c["tx_muted"] > 0 and c["rx_muted"] >= 1
    assert _inject(gcs, LINK, OK) == mav.MAV_RESULT_ACCEPTED
    comp.wait("HEARTBEAT", 3.0)
    assert comp.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0, target=T).result == \
        mav.MAV_RESULT_ACCEPTED                             # and it answers again


@pytest.mark.parametrize("unit, ftype, instance", [
    (mav.FAILURE_UNIT_SENSOR_GYRO, OFF, 0),                 # no IMU model to fail
    (GPS, mav.FAILURE_TYPE_WRONG, 0),                       # not modelled here
    (GPS, OFF, 2),                                          # one receiver
    (LINK, STUCK, 0),
    (LINK, OFF, 3),                                         # two links
])
def test_what_is_not_injected_is_unsupported(vehicles, unit, ftype, instance):  # noqa: F811
    _, comp, _ = vehicles(speedup=2.0, sysid=SYSID)
    _enable(comp)
    assert _inject(comp, unit, ftype, instance) == mav.MAV_RESULT_UNSUPPORTED
    assert comp.wait("GPS_RAW_INT", 3.0).fix_type >= mav.GPS_FIX_TYPE_3D_FIX


def test_ardupilot_has_no_inject_failure_but_its_sim_gps_switches(vehicles):  # noqa: F811
    _, comp, _ = vehicles(speedup=2.0, sysid=SYSID, firmware="ardupilot")
    assert _inject(comp, GPS, OFF) == mav.MAV_RESULT_UNSUPPORTED
    comp.send(mav.MAVLink_param_set_message(*T, b"SYS_FAILURE_EN", 1.0, mav.MAV_PARAM_TYPE_REAL32))
    comp.send(mav.MAVLink_param_set_message(*T, b"SIM_GPS1_ENABLE", 0.0, mav.MAV_PARAM_TYPE_REAL32))
    seen: list = []
    p = comp.wait("PARAM_VALUE", 3.0, collect=seen)
    assert p.param_id == "SIM_GPS1_ENABLE" and p.param_value == 0.0   # and no SYS_FAILURE_EN
    assert any(m.get_type() == "STATUSTEXT" and "SYS_FAILURE_EN" in m.text for m in seen)
    comp.wait("GPS_RAW_INT", 3.0, cond=lambda m: m.fix_type == mav.GPS_FIX_TYPE_NO_GPS)
    # the same switch under its older name, the other way round
    comp.send(mav.MAVLink_param_set_message(*T, b"SIM_GPS_DISABLE", 0.0, mav.MAV_PARAM_TYPE_REAL32))
    assert comp.wait("PARAM_VALUE", 3.0).param_value == 0.0
    comp.wait("GPS_RAW_INT", 3.0, cond=lambda m: m.fix_type >= mav.GPS_FIX_TYPE_3D_FIX)
    comp.send(mav.MAVLink_param_request_read_message(*T, b"SIM_GPS1_ENABLE", -1))
    assert comp.wait("PARAM_VALUE", 3.0, cond=lambda m: m.param_id == "SIM_GPS1_ENABLE"
                     ).param_value == 1.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mavsdk_failure_plugin_turns_the_gps_off_and_on():
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.failure import Failure, FailureType, FailureUnit
    from mavsdk.plugins.param import Param

    port = _free_udp_port()
    gcs = Client()
    vehicle = ThreadedVehicles(one_vehicle(SYSID, port, gcs.port), speedup=1.0)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        param = Param(system)
        param.set_param_int("SYS_FAILURE_EN", 1)          # raises unless it took
        assert param.get_param_int("SYS_FAILURE_EN") == 1
        # The plugin reads SYS_FAILURE_EN as it starts (and hears changes later on a
        # callback thread): made after the set, its first inject waits for that read.
        failure = Failure(system)
        failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)    # raises unless ACCEPTED
        gcs.wait("GPS_RAW_INT", 5.0, cond=lambda m: m.fix_type == mav.GPS_FIX_TYPE_NO_GPS)
        failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
        gcs.wait("GPS_RAW_INT", 5.0, cond=lambda m: m.fix_type >= mav.GPS_FIX_TYPE_3D_FIX)
        assert vehicle.endpoints[0].counters["injected_gps_off"] == 1
        assert math.isfinite(vehicle.endpoints[0].params.value("SYS_FAILURE_EN"))
    finally:
        sdk.destroy()
        vehicle.stop()
        gcs.close()
