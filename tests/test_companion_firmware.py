"""The companion against each firmware (in-process Node, real UDP and Zenoh, a fake
autopilot): ``auto`` output picks SET_ATTITUDE_TARGET for ArduPilot and acceleration for
a PX4 vehicle that advertises it; the companion asks ArduPlane for GUIDED (15) and
respects a mode chosen elsewhere, as it does OFFBOARD on PX4."""
from __future__ import annotations

import math

from companion_support import swarm_id, wait_for, write_scenario
from inproc_companion import companions
from pymavlink.dialects.v20 import common as mav

FIXTURES = (companions,)    # pytest finds the fixture by this module's name for it

GUIDED = 15


def fly_attitude(c, t):
    """One own-state update at vehicle time t[0] += 0.02; the attitude it caused."""
    t[0] += 0.02
    n = len(c.fake.attitudes)
    c.fake.heartbeat()
    c.fake.fix(t[0], c.pos(t[0]), c.vel)
    wait_for(lambda: len(c.fake.attitudes) > n, 3.0, "an attitude from the companion", c.step)
    return c.fake.attitudes[-1][1]


def test_ardupilot_gets_attitudes_and_guided_and_keeps_a_mode_chosen_elsewhere(tmp_path,
                                                                              companions):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1],
                          companion={"link_timeout_s": 0.3})
    c = companions(path, [1], firmware="ardupilot", output=True)[1]
    t = [-0.02]                # the first fix at t = 0: the main leader on its trajectory
    m = fly_attitude(c, t)
    assert c.node.output_kind() == "attitude" and not c.fake.setpoints
    assert m.type_mask == 0x07 and (m.target_system, m.target_component) == (1, 1)
    assert 0.0 < m.thrust < 1.0 and all(math.isfinite(x) for x in m.q)
    wait_for(lambda: (fly_attitude(c, t), c.fake.offboard)[1], 3.0, "GUIDED asked for")
    asks = [x for x in c.fake.commands if x.command == mav.MAV_CMD_DO_SET_MODE]
    assert all(int(x.param2) == GUIDED and int(x.param1) & 1 for x in asks)
    wait_for(lambda: (fly_attitude(c, t), c.node.all_counters()["in_offboard"] == 1)[1], 3.0,
             "the companion to see GUIDED")
    # A ground station chooses LOITER after a gap in our stream longer than PX4's
    # offboard timeout: ArduPlane stays in GUIDED through any gap, so the switch was
    # someone's choice all the same, and the companion leaves it there.
    t[0] += 2.0
    c.fake.offboard = False
    wait_for(lambda: (fly_attitude(c, t), c.node.all_counters()["in_offboard"] == 2)[1], 3.0,
             "the companion to see it was released")
    before = len([x for x in c.fake.commands if x.command == mav.MAV_CMD_DO_SET_MODE])
    for _ in range(150):                      # 3 s of vehicle time: 3 retry periods
        fly_attitude(c, t)
    assert len([x for x in c.fake.commands if x.command == mav.MAV_CMD_DO_SET_MODE]) == before
    assert not c.fake.offboard and c.node.counters["offboard_released"] == 1


def test_auto_flies_acceleration_on_a_px4_that_advertises_it(tmp_path, companions):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1])
    c = companions(path, [1], output=True)[1]
    assert c.node.output.setting == "auto"
    t = [-0.02]                # the first fix at t = 0: the main leader on its trajectory

    def step_fix():
        t[0] += 0.02
        c.fake.heartbeat()
        c.fake.fix(t[0], c.pos(t[0]), c.vel)
        for _ in range(5):
            c.step()
        return c.fake.setpoints

    wait_for(step_fix, 5.0, "an acceleration setpoint after AUTOPILOT_VERSION")
    assert c.node.advertises_accel and c.node.output_kind() == "acceleration"
    asked = [x for x in c.fake.commands if x.command == mav.MAV_CMD_REQUEST_MESSAGE]
    assert [int(x.param1) for x in asked] == [mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION]
    # Before the answer it sent attitudes (what every fixed-wing autopilot flies), none after.
    n_att = len(c.fake.attitudes)
    for _ in range(10):
        step_fix()
    assert len(c.fake.attitudes) == n_att
