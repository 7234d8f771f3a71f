"""MAVSDK against a vehicle started on the ground (formation-sitl --on-ground): it
reports disarmed and not in the air, arms, reads armed, and disarms on the ground,
as on a PX4 SITL that boots on its runway."""
from __future__ import annotations

import pytest

mavsdk = pytest.importorskip("mavsdk")

from sitl_support import Client, ThreadedVehicles  # noqa: E402 - after the mavsdk skip, as pytest documents
from test_sitl_ground import _ground_spec  # noqa: E402
from test_sitl_mavsdk import _free_udp_port, _until  # noqa: E402


@pytest.mark.timeout(60)
@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
def test_mavsdk_arms_a_vehicle_on_the_ground_and_sees_it_armed_not_in_air(firmware):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    port = _free_udp_port()
    gcs = Client()
    vehicle = ThreadedVehicles(_ground_spec(1, port, gcs.port, firmware), speedup=1.0)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK did not discover the vehicle"
        tel, action = Telemetry(system), Action(system)
        _until(lambda: tel.health().is_global_position_ok, 5.0, "a global position")
        assert tel.armed() is False and tel.in_air() is False
        pos = tel.position()
        assert abs(pos.relative_altitude_m) < 0.05                    # on the ground at home
        action.arm()                      # raises ActionError unless ACCEPTED
        _until(tel.armed, 3.0, "armed")
        assert tel.in_air() is False
        action.disarm()                   # on the ground: no force needed
        _until(lambda: tel.armed() is False, 3.0, "disarmed")
        assert vehicle.endpoints[0].counters["handler_errors"] == 0
    finally:
        sdk.destroy()
        vehicle.stop()
        gcs.close()
