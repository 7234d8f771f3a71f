"""MAVProxy's fast parameter download (its ``ftp`` module fetching
``@PARAM/param.pck?withdefaults=1``, as it does on connect to an ArduPilot) against the
ardupilot personality over real loopback UDP: it completes by FTP, with no time-out and
no fall-back to PARAM_REQUEST_LIST, and what it got is the vehicle's own table, checked
against the PARAM_VALUEs a separate pymavlink client reads."""
from __future__ import annotations

import shutil

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import Client, ThreadedVehicles, one_vehicle, param_values
from test_mavproxy import MAVPROXY, SYSID, MavProxy, _free_udp_port

# Set before MAVProxy connects, so its FTP copy must carry it (and its boot default).
CHANGED = ("WP_RADIUS", 75.0)
BOOT_WP_RADIUS = 90.0          # sitl.params.ARDUPLANE_NAV_PARAMS, ArduPlane's default


@pytest.fixture
def arduplane(tmp_path):
    if not MAVPROXY.exists() and shutil.which("mavproxy.py") is None:
        pytest.skip("mavproxy not installed (pip install -e '.[test]')")
    watcher = Client()
    port = _free_udp_port()
    vehicle = ThreadedVehicles(one_vehicle(SYSID, watcher.port, port), 1.0, firmware="ardupilot")
    yield vehicle, watcher, tmp_path, port
    vehicle.stop()
    watcher.close()


def test_mavproxy_downloads_the_parameters_by_ftp(arduplane):
    vehicle, watcher, tmp_path, port = arduplane
    ep = vehicle.endpoints[0]
    n = len(ep.params)
    watcher.wait("HEARTBEAT", 5.0)
    name, value = CHANGED
    watcher.send(mav.MAVLink_param_set_message(SYSID, 1, name.encode(), value,
                                               mav.MAV_PARAM_TYPE_REAL32))
    watcher.wait("PARAM_VALUE", 5.0, cond=lambda m: m.param_id == name and m.param_value == value)
    truth = param_values(watcher, SYSID, n)

    mp = MavProxy(port, tmp_path, modules="param,ftp")
    try:
        mp.expect(r"Detected vehicle")
        # MAVProxy's FTP retry is 0.5 s and it gives up after a few; the fall-back would
        # print "Received N parameters" without "(ftp)".
        line = mp.expect(r"Received \d+ parameters", timeout_s=20.0)
        assert line == f"Received {n} parameters (ftp)", mp.drain()[-20:]
        assert ep.counters["ftp_requests"] >= 2              # the open, a burst
        assert not any("ftp open failed" in x or "Nack" in x for x in mp.drain())
        mp.send(f"param show {name}")
        mp.expect(rf"{name}\s+75\.0")
        mp.send("param save got.parm")
        mp.expect(r"Saved \d+ parameters")
        saved = {}
        for row in (tmp_path / "got.parm").read_text().splitlines():
            k, v = row.split()
            saved[k] = float(v)
        assert saved.keys() == truth.keys()
        for k, v in truth.items():       # MAVProxy saves with %f: 6 decimals
            assert saved[k] == pytest.approx(v, abs=1e-6, rel=1e-6), k
        # the boot value came as its default (withdefaults=1), which PARAM_VALUE can't
        # carry: MAVProxy's diff against the defaults shows that one change and no other
        mp.send("param diff")
        mp.expect(r"Parameter\s+Current\s+Default")
        mp.expect(rf"{name}\s+75\.000000 {BOOT_WP_RADIUS:f}")
    finally:
        mp.close()

