"""MAVSDK, an independent C++ MAVLink stack, flies the vehicle with no knowledge of it:
discovery, telemetry, arming, Offboard.set_acceleration_ned / start / stop.

mavsdk 4.x on PyPI is the native binding (libcmavsdk via ctypes, no gRPC server):
``Mavsdk(Configuration...)``, ``add_any_connection("udpin://127.0.0.1:PORT")``,
``first_autopilot``, and blocking plugin calls."""
from __future__ import annotations

import math
import socket
import time

import pytest

mavsdk = pytest.importorskip("mavsdk")

from sitl_support import Client, ThreadedVehicles, one_vehicle  # noqa: E402 - after the mavsdk skip, as pytest documents


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _until(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)     # polling MAVSDK's cached telemetry, not synchronising
    raise AssertionError(f"{what} not within {timeout_s} s")


@pytest.mark.timeout(60)
def test_mavsdk_discovers_reads_arms_and_flies_offboard_acceleration():
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import AccelerationNed, Offboard
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    port = _free_udp_port()
    gcs = Client()
    vehicle = ThreadedVehicles(one_vehicle(1, port, gcs.port, armed=False), speedup=1.0)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0   # SUCCESS
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        tel, action, offboard = Telemetry(system), Action(system), Offboard(system)

        pos = _until(lambda: (p := tel.position()) and p.relative_altitude_m > 50 and p,
                     5.0, "position")
        assert pos.relative_altitude_m == pytest.approx(100.0, abs=5.0)
        assert pos.latitude_deg == pytest.approx(47.3977, abs=0.01)
        vel = tel.velocity_ned()
        assert 8.0 < vel.north_m_s < 16.0 and abs(vel.east_m_s) < 1.0   # gliding north
        att = tel.attitude_euler()
        assert abs(att.roll_deg) < 5.0 and abs(att.yaw_deg) < 5.0
        assert tel.flight_mode() == FlightMode.HOLD
        assert tel.armed() is False and tel.in_air() is True

        action.arm()                      # raises ActionError unless ACCEPTED
        _until(tel.armed, 3.0, "armed")

        course0 = math.atan2(tel.velocity_ned().east_m_s, tel.velocity_ned().north_m_s)
        offboard.set_acceleration_ned(AccelerationNed(0.0, 3.0, 0.0))   # east
        offboard.start()                  # DO_SET_MODE OFFBOARD, retried by MAVSDK
        _until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0, "OFFBOARD")
        _until(lambda: tel.velocity_ned().east_m_s > 4.0, 5.0, "turn to the east")
        course1 = math.atan2(tel.velocity_ned().east_m_s, tel.velocity_ned().north_m_s)
        assert course1 - course0 > math.radians(15)        # the ground track turned east
        offboard.stop()                   # PX4 semantics: back to Hold
        _until(lambda: tel.flight_mode() == FlightMode.HOLD, 3.0, "HOLD")
        c = vehicle.endpoints[0].counters
        assert c["setpoints_accepted"] > 10 and c["setpoints_refused"] == 0
        assert c["handler_errors"] == 0
    finally:
        sdk.destroy()
        vehicle.stop()
        gcs.close()
