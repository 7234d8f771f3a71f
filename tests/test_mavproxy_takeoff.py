"""MAVProxy against an ArduPlane on the ground (formation-sitl --firmware ardupilot
--on-ground): its ``takeoff N`` (COMMAND_LONG MAV_CMD_NAV_TAKEOFF, param7 = N) is
answered FAILED as a fixed-wing ArduPlane answers it, and the plane's way, ``mode
TAKEOFF`` then ``arm throttle``, flies the takeoff to TKOFF_ALT, judged from the
vehicle's own streams (a separate pymavlink client on the companion link)."""
from __future__ import annotations

import shutil

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, ThreadedVehicles
from test_mavproxy import MAVPROXY, SYSID, MavProxy, _free_udp_port
from test_sitl_ground import _ground_spec

TAKEOFF = 13                              # ArduPlane's TAKEOFF mode number


@pytest.mark.timeout(60)
def test_mavproxy_takeoff_is_failed_and_mode_takeoff_flies_to_tkoff_alt(tmp_path):
    if not MAVPROXY.exists() and shutil.which("mavproxy.py") is None:
        pytest.skip("mavproxy not installed (pip install -e '.[test]')")
    watcher = Client()
    port = _free_udp_port()
    vehicle = ThreadedVehicles(_ground_spec(SYSID, watcher.port, port, "ardupilot"), speedup=4.0)
    mp = MavProxy(port, tmp_path)
    try:
        mp.expect(r"Detected vehicle 2:1")
        mp.send("takeoff 40")
        mp.expect(r"NAV_TAKEOFF: FAILED")
        mp.send("mode TAKEOFF")
        mp.expect(r"Mode TAKEOFF")
        watcher.wait("HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == TAKEOFF)
        mp.send("arm throttle")
        mp.expect(r"(?<!DIS)ARMED")
        seen = []
        # TKOFF_ALT 50 m: TAKEOFF mode is done 2 m below it and loiters there.
        watcher.wait("GLOBAL_POSITION_INT", 30.0, collect=seen,
                     cond=lambda m: m.relative_alt >= 48_000)
        texts = [m.text for m in seen if m.get_type() == "STATUSTEXT"]
        assert "Takeoff to 50m for 200.0m heading 90.0 deg" in texts
        assert any(t.startswith("Triggered AUTO") for t in texts)
        hb = watcher.wait("HEARTBEAT", 5.0)
        assert hb.custom_mode == TAKEOFF and hb.system_status == mav.MAV_STATE_ACTIVE
        assert watcher.wait("EXTENDED_SYS_STATE", 5.0).landed_state == \
            mav.MAV_LANDED_STATE_IN_AIR
    finally:
        mp.close()
        vehicle.stop()
        watcher.close()
