"""MAVSDK's action.takeoff() against a vehicle started on the ground (formation-sitl
--on-ground), as on each firmware: PX4 takes the MAV_CMD_NAV_TAKEOFF MAVSDK sends (every
param NaN: its altitude is MIS_TAKEOFF_ALT, which set_takeoff_altitude writes), flies
Takeoff with landed_state TAKEOFF and ends in Hold at that altitude; a fixed-wing
ArduPlane answers FAILED (MAVSDK switches it to GUIDED and sends the altitude in param7:
only a quadplane takes a user takeoff)."""
from __future__ import annotations

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk_support import Run  # noqa: E402 - after the mavsdk skip, as pytest documents
from test_sitl_mavsdk import _until  # noqa: E402


@pytest.mark.timeout(60)
def test_mavsdk_takeoff_on_px4_climbs_to_mis_takeoff_alt_and_holds():
    from mavsdk.plugins.telemetry import FlightMode, LandedState
    run = Run("px4", 4.0)
    tel, action, vehicle = run.tel, run.action, run.vehicle
    try:
        assert action.get_takeoff_altitude() == pytest.approx(2.5)      # PX4's default
        action.set_takeoff_altitude(30.0)                               # MIS_TAKEOFF_ALT
        assert vehicle.endpoints[0].params.value("MIS_TAKEOFF_ALT") == 30.0
        action.arm()
        action.takeoff()                  # raises ActionError unless ACCEPTED
        _until(lambda: tel.landed_state() == LandedState.TAKING_OFF, 5.0, "TAKING_OFF")
        assert tel.flight_mode() == FlightMode.TAKEOFF
        # Past the clearance altitude PX4 goes to Hold and says IN_AIR.
        _until(lambda: tel.flight_mode() == FlightMode.HOLD, 20.0, "Hold after the takeoff")
        _until(lambda: tel.landed_state() == LandedState.IN_AIR, 5.0, "IN_AIR")
        assert tel.in_air()
        assert tel.position().relative_altitude_m > 29.0
        assert vehicle.endpoints[0].counters["handler_errors"] == 0
    finally:
        run.close()


@pytest.mark.timeout(60)
def test_mavsdk_takeoff_on_a_fixed_wing_arduplane_is_failed():
    from mavsdk.plugins.action import ActionError, ActionResult
    run = Run("ardupilot", 2.0)
    tel, action, vehicle = run.tel, run.action, run.vehicle
    try:
        action.arm()
        with pytest.raises(ActionError) as err:
            action.takeoff()
        assert err.value.args[0] == ActionResult.FAILED
        assert vehicle.endpoints[0].counters["cmd_22_result_4"] == 1      # NAV_TAKEOFF FAILED
        assert tel.in_air() is False and vehicle.host.fleet.on_ground[0]
    finally:
        run.close()
