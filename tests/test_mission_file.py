"""Mission files (swarm.scenario.mission_file): QGC .plan and QGC WPL 110, hand-written, and every
refusal named by file, item and what was wrong."""
from __future__ import annotations

import json

import pytest
from pymavlink.dialects.v20 import common as mav

from messages.config import ConfigError
from swarm.scenario.mission_file import load_mission

HOME = [47.397742, 8.545594, 0.0]


def _wp(jid, lat, lon, alt=100.0, command=mav.MAV_CMD_NAV_WAYPOINT, frame=3, p1=0, p3=0):
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": jid,
            "frame": frame, "params": [p1, 0, p3, None, lat, lon, alt]}


def _plan(tmp_path, items, home=HOME, name="m.plan"):
    doc = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
           "mission": {"version": 2, "firmwareType": 3, "plannedHomePosition": home,
                       "items": items}}
    p = tmp_path / name
    p.write_text(json.dumps(doc))
    return p


def _speed(jid, speed):
    return {"type": "SimpleItem", "autoContinue": True, "command": mav.MAV_CMD_DO_CHANGE_SPEED,
            "doJumpId": jid, "frame": 2, "params": [0, speed, -1, 0, 0, 0, 0]}


def test_plan_items_numbered_per_firmware(tmp_path):
    path = _plan(tmp_path, [_wp(1, 47.40, 8.55), _speed(2, 18.0), _wp(3, 47.41, 8.55, 120.0),
                            {"type": "SimpleItem", "autoContinue": True, "doJumpId": 4,
                             "command": mav.MAV_CMD_DO_JUMP, "frame": 2,
                             "params": [1, 2, 0, 0, 0, 0, 0]}])
    m = load_mission(path, "px4")
    px4 = m.items("px4")
    assert [i.seq for i in px4] == [0, 1, 2, 3]
    assert px4[0].command == mav.MAV_CMD_NAV_WAYPOINT and px4[0].current == 1
    # 47.40 deg as MISSION_ITEM_INT's 1e-7 degrees; QGC's null yaw sent as 0.
    assert px4[0].x == 474000000 and px4[0].y == 85500000 and px4[0].param4 == 0.0
    assert px4[1].param2 == 18.0 and px4[2].z == 120.0
    assert px4[3].param1 == 0.0          # doJumpId 1 is PX4's seq 0
    ap = load_mission(path, "ardupilot").items("ardupilot")
    assert [i.seq for i in ap] == [0, 1, 2, 3, 4]
    # ArduPilot's item 0: home, from plannedHomePosition, AMSL (MAV_FRAME_GLOBAL).
    assert (ap[0].x, ap[0].y, ap[0].z, ap[0].frame) == (473977420, 85455940, 0.0, 0)
    assert ap[4].param1 == 1.0           # doJumpId 1 is ArduPilot's seq 1
    assert ap[1].current == 1 and ap[0].current == 0


WPL = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t0.0\t1
1\t0\t3\t16\t0\t0\t0\t0\t47.400000\t8.550000\t100.0\t1
2\t0\t3\t19\t30\t0\t150\t0\t47.401000\t8.550000\t100.0\t1
3\t0\t3\t177\t1\t1\t0\t0\t0\t0\t0\t1
4\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1
"""


def test_wpl_read_through_mavwp(tmp_path):
    p = tmp_path / "m.waypoints"
    p.write_text(WPL)
    m = load_mission(p, "ardupilot")
    assert m.home == (47.397742, 8.545594, 0.0)
    ap = m.items("ardupilot")
    assert [i.command for i in ap] == [16, 16, 19, 177, 20]
    assert ap[2].param1 == 30.0 and ap[2].param3 == 150.0
    assert ap[3].param1 == 1.0           # line 1 is seq 1 with home at 0
    px4 = m.items("px4")
    assert [i.command for i in px4] == [16, 19, 177, 20] and px4[2].param1 == 0.0


@pytest.mark.parametrize("items, firmware, words", [
    # Commands this SITL's personalities do not fly: refused before anything flies.
    ([_wp(1, 47.4, 8.55, command=mav.MAV_CMD_NAV_LOITER_TO_ALT)], "px4",
     ["item 1 (doJumpId 1)", "MAV_CMD_NAV_LOITER_TO_ALT", "not flown by a px4 vehicle"]),
    ([_wp(1, 47.4, 8.55), _wp(2, 47.4, 8.56, command=mav.MAV_CMD_NAV_SPLINE_WAYPOINT)],
     "ardupilot", ["item 2 (doJumpId 2)", "MAV_CMD_NAV_SPLINE_WAYPOINT", "ardupilot"]),
    ([_wp(1, 47.4, 8.55, frame=10)], "ardupilot",
     ["item 1 (doJumpId 1)", "frame MAV_FRAME_GLOBAL_TERRAIN_ALT", "expected"]),
    ([_wp(1, 91.0, 8.55)], "px4", ["item 1", "latitude 91.0", "-90..90"]),
    ([_wp(1, 47.4, -181.0)], "px4", ["item 1", "longitude -181.0", "-180..180"]),
    ([_wp(1, 47.4, 8.55), _wp(2, None, 8.55)], "px4", ["item 2 (doJumpId 2)", "param5 (latitude)",
                                                        "missing"]),
    ([_wp(1, 47.4, 8.55), _speed(2, 0.0)], "px4", ["item 2", "param2 (speed) = 0"]),
    ([{"type": "ComplexItem", "complexItemType": "survey"}], "px4",
     ["item 1", "ComplexItem 'survey' is not supported"]),
    ([{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0] * 7}], "px4",
     ["item 1", "autoContinue: missing"]),
    ([{"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
       "params": [0, 0, 0]}], "px4", ["item 1", "params", "expected 7 numbers"]),
    ([_wp(1, 47.4, 8.55), {"type": "SimpleItem", "autoContinue": True, "doJumpId": 2,
                           "command": 177, "frame": 2, "params": [9, 1, 0, 0, 0, 0, 0]}],
     "px4", ["item 2 (doJumpId 2)", "MAV_CMD_DO_JUMP", "param1 = 9", "doJumpId of an item"]),
    ([_wp(1, 47.4, 8.55), _wp(1, 47.4, 8.56)], "px4", ["item 2 (doJumpId 1)", "used by item 1"]),
    ([_speed(1, 18.0)], "px4", ["no waypoint or loiter item"]),
])
def test_plan_refusals_name_the_item(tmp_path, items, firmware, words):
    path = _plan(tmp_path, items)
    with pytest.raises(ConfigError) as e:
        load_mission(path, firmware)
    text = str(e.value)
    assert "\n" not in text and text.startswith(str(path))
    for w in words:
        assert w in text, text


def test_plan_nan_and_bad_json(tmp_path):
    p = tmp_path / "nan.plan"
    # Python's json reads NaN/Infinity tokens (QGC never writes them): refused.
    p.write_text(json.dumps({"fileType": "Plan", "mission": {"items": [_wp(1, 47.4, 8.55)]}})
                 .replace("100.0", "NaN"))
    with pytest.raises(ConfigError, match=r"item 1 \(doJumpId 1\)\.param7 = nan: expected a finite"):
        load_mission(p, "px4")
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_mission(p, "px4")
    p.write_text(json.dumps({"fileType": "Fence"}))
    with pytest.raises(ConfigError, match="expected 'Plan'"):
        load_mission(p, "px4")
    with pytest.raises(ConfigError, match="no such mission file"):
        load_mission(tmp_path / "absent.plan", "px4")
    p.write_text("hello")
    with pytest.raises(ConfigError, match="not a mission file"):
        load_mission(p, "px4")


@pytest.mark.parametrize("line, words", [
    ("1\t0\t3\t16\t0\t0\t0\t0\t47.4\t8.55\t100.0", ["line 1", "11 values"]),
    ("1\t0\t3\t16\t0\t0\t0\t0\tnan\t8.55\t100.0\t1", ["line 1", "nan", "finite"]),
    ("1\t0\t3\t31\t0\t0\t0\t0\t47.4\t8.55\t100.0\t1", ["line 1", "MAV_CMD_NAV_LOITER_TO_ALT"]),
    ("1\t0\t3\t16\t0\t0\t0\t0\t47.4\t200.0\t100.0\t1", ["line 1", "longitude 200.0"]),
    ("1\t0\t3\t177\t7\t1\t0\t0\t0\t0\t0\t1", ["line 1", "MAV_CMD_DO_JUMP", "p1 = 7"]),
    ("1\t0\tx\t16\t0\t0\t0\t0\t47.4\t8.55\t100.0\t1", ["line 1"]),
])
def test_wpl_refusals_name_the_line(tmp_path, line, words):
    p = tmp_path / "bad.waypoints"
    p.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t0.0\t1\n"
                 + line + "\n")
    with pytest.raises(ConfigError) as e:
        load_mission(p, "ardupilot")
    text = str(e.value)
    assert "\n" not in text and text.startswith(str(p))
    for w in words:
        assert w in text, text


def test_wpl_other_version_refused(tmp_path):
    p = tmp_path / "old.waypoints"
    p.write_text("QGC WPL 100\n")
    with pytest.raises(ConfigError, match="expected the 'QGC WPL 110' format"):
        load_mission(p, "px4")
