"""MAVSDK's action.land() on the PX4 personality (MAV_CMD_NAV_LAND by COMMAND_LONG): Land
mode (AUTO:LAND), the corkscrew down where it was asked, LANDING then ON_GROUND as
MAVSDK reads them, and the disarm COM_DISARM_LAND after the touchdown."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mav

mavsdk = pytest.importorskip("mavsdk")

from sitl_support import Client, ThreadedVehicles  # noqa: E402 - after the mavsdk skip, as pytest documents
from test_sitl_landing import _air_spec  # noqa: E402
from test_sitl_mavsdk import _free_udp_port, _until  # noqa: E402


@pytest.mark.timeout(60)
def test_mavsdk_land_brings_a_px4_down_where_it_is_and_it_disarms():
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

    port = _free_udp_port()
    gcs = Client()
    # 20 m up; FW_LND_AIRSPD 12 m/s (the paper MAV stalls near FW_AIRSPD_MIN): the
    # corkscrew sinks at 12 sin(5 deg) = 1.05 m/s, about 20 s of simulated time.
    vehicle = ThreadedVehicles(_air_spec(port, gcs.port, "px4", 20.0, {"FW_LND_AIRSPD": 12.0}),
                               speedup=10.0)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        tel, action = Telemetry(system), Action(system)
        _until(lambda: tel.health().is_global_position_ok, 5.0, "a global position")
        _until(lambda: tel.armed() and tel.in_air(), 3.0, "armed, in the air")
        action.land()                     # raises ActionError unless ACCEPTED
        _until(lambda: tel.flight_mode() == FlightMode.LAND, 3.0, "Land mode")
        _until(lambda: tel.landed_state() == LandedState.LANDING, 3.0, "LANDING")
        _until(lambda: tel.landed_state() == LandedState.ON_GROUND, 30.0, "ON_GROUND")
        _until(lambda: tel.armed() is False, 5.0, "disarmed")
        assert tel.in_air() is False
        ep = vehicle.endpoints[0]
        ld = ep.control.nav.landing
        assert ld is not None and not ld.crashed and ld.touchdown_sink_mps < 2.1336
        # Down on its circle: NAV_LOITER_RAD (80 m) about where it was asked to land.
        (n, e), (cn, ce) = ld.touchdown_ne, ld.leg.b
        assert abs(math.hypot(n - cn, e - ce) - 80.0) < 10.0
        assert ep.counters[f"cmd_{mav.MAV_CMD_NAV_LAND}_result_{mav.MAV_RESULT_ACCEPTED}"] == 1
        assert ep.counters["handler_errors"] == 0
    finally:
        sdk.destroy()
        vehicle.stop()
        gcs.close()
