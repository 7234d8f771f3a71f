"""MAVSDK against a vehicle started on the ground (formation-sitl --on-ground): it
reports disarmed and not in the air, arms, reads armed, and disarms on the ground,
as on a PX4 SITL that boots on its runway."""
from __future__ import annotations

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mavsdk_support import Run  # noqa: E402 - after the mavsdk skip, as pytest documents
from test_sitl_mavsdk import _until  # noqa: E402


@pytest.mark.timeout(60)
@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
def test_mavsdk_arms_a_vehicle_on_the_ground_and_sees_it_armed_not_in_air(firmware):
    run = Run(firmware, 1.0)              # reports disarmed and not in the air (Run checks)
    tel, action = run.tel, run.action
    try:
        pos = tel.position()
        assert abs(pos.relative_altitude_m) < 0.05                    # on the ground at home
        action.arm()                      # raises ActionError unless ACCEPTED
        _until(tel.armed, 3.0, "armed")
        assert tel.in_air() is False
        action.disarm()                   # on the ground: no force needed
        _until(lambda: tel.armed() is False, 3.0, "disarmed")
        assert run.ep.counters["handler_errors"] == 0
    finally:
        run.close()
