"""MAVSDK (the native stack, pip mavsdk 4.x) against each personality, doing what
MAVSDK-Python's examples do: ``geofence.py`` (home from telemetry, an inclusion square
0.0001 deg about it, ``upload_geofence``) and ``mission_import.py``'s rally points (a
QGroundControl plan imported, ``upload_rally_points``). Both used to fail (ERROR,
UNSUPPORTED); both succeed now, and what MAVSDK sent is what the vehicle keeps."""
from __future__ import annotations

import json

import pytest

mavsdk = pytest.importorskip("mavsdk")

from mission_support import HOME_LAT, HOME_LON  # noqa: E402 - after the skip
from pymavlink.dialects.v20 import common as mav  # noqa: E402
from sitl_support import Client, ThreadedVehicles, one_vehicle  # noqa: E402
from test_mavsdk_mission import _connect  # noqa: E402
from test_sitl_mavsdk import _free_udp_port, _until  # noqa: E402

pytestmark = pytest.mark.timeout(60)

RALLY = [(47.3986, 8.5456, 80.0), (47.3970, 8.5470, 90.0)]
PLAN = {"fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "mission": {"cruiseSpeed": 15, "firmwareType": 12, "hoverSpeed": 5, "items": [],
                    "plannedHomePosition": [HOME_LAT, HOME_LON, 488], "vehicleType": 1,
                    "version": 2},
        "rallyPoints": {"points": [list(p) for p in RALLY], "version": 2}}


@pytest.mark.parametrize("firmware", ["px4", "ardupilot"])
def test_mavsdk_examples_geofence_and_rally_upload(firmware):
    from mavsdk.plugins.geofence import FenceType, Geofence, GeofenceData, Point, Polygon
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.telemetry import Telemetry
    port = _free_udp_port()
    listener = Client()
    vehicle = ThreadedVehicles(one_vehicle(1, listener.port, port), 4.0, firmware=firmware)
    sdk = None
    try:
        sdk, system = _connect(port)
        tel = Telemetry(system)
        home = _until(lambda: (h := tel.home()) and abs(h.latitude_deg) > 1.0 and h, 10.0,
                      "MAVSDK's home position")
        lat, lon = home.latitude_deg, home.longitude_deg
        assert (lat, lon) == pytest.approx((HOME_LAT, HOME_LON), abs=1e-6)
        # examples/geofence.py: four points 0.0001 deg about home, an inclusion polygon.
        points = [Point(lat - 0.0001, lon - 0.0001), Point(lat + 0.0001, lon - 0.0001),
                  Point(lat + 0.0001, lon + 0.0001), Point(lat - 0.0001, lon + 0.0001)]
        # (It raises GeofenceError on any result but SUCCESS.)
        Geofence(system).upload_geofence(GeofenceData([Polygon(points, FenceType.INCLUSION)], []))
        stored = vehicle.endpoints[0].control.mission.fence
        assert [it.command for it in stored] == [mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4
        assert [it.param1 for it in stored] == [4.0] * 4
        assert [(it.x, it.y) for it in stored] == [
            (round(p.latitude_deg * 1e7), round(p.longitude_deg * 1e7)) for p in points]
        # examples/mission_import.py: the plan's rally points, uploaded as they import.
        raw = MissionRaw(system)
        data = raw.import_qgroundcontrol_mission_from_string(json.dumps(PLAN))
        assert len(data.rally_items) == 2
        raw.upload_rally_points(data.rally_items)
        rally = vehicle.endpoints[0].control.mission.rally
        assert [it.command for it in rally] == [mav.MAV_CMD_NAV_RALLY_POINT] * 2
        assert [(it.x / 1e7, it.y / 1e7, it.z) for it in rally] == [
            pytest.approx(p, abs=1e-6) for p in RALLY]
        back = raw.download_rallypoints()
        assert [(b.x, b.y) for b in back] == [(it.x, it.y) for it in rally]
    finally:
        del sdk
        vehicle.stop()
        listener.close()
