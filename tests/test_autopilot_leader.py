"""[trajectory] kind = "autopilot": the main leader's companion publishes its state and
status and sends its vehicle no setpoint and no mode change, over a real UDP link and a
real Zenoh session, while its follower takes it as its leader (companion.node
AutopilotLeaderNode); and the scenario keys that go with it, refused when inconsistent."""
from __future__ import annotations

import numpy as np
import pytest
from companion_support import BusWatcher, swarm_id, wait_for, write_scenario
from pymavlink.dialects.v20 import common as mav

from companion.controller import ROLE_MAIN_LEADER
from companion.node import AutopilotLeaderNode, Node
from companion.scenario import load_companion_scenario
from companion.trajectory import AutopilotFlown
from messages.config import ConfigError

MODE_SETTERS = {mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_DO_SET_STANDARD_MODE,
                mav.MAV_CMD_MISSION_START, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH}


def _autopilot_scenario(tmp_path, sysids, trajectory='kind = "autopilot"'):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), sysids,
                          companion={"state_rate_hz": 50.0})
    text = path.read_text().replace('kind = "straight"\nspeed_mps = 15.0', trajectory)
    path.write_text(text)
    return path


@pytest.mark.timeout(60)
def test_leader_sends_nothing_but_is_followed(tmp_path, companions):
    path = _autopilot_scenario(tmp_path, [1, 2])
    cs = companions(path, [1, 2])
    leader, follower = cs[1], cs[2]
    assert isinstance(leader.node, AutopilotLeaderNode) and type(follower.node) is Node
    watcher = BusWatcher(leader.scenario.swarm_id, list(companions.ports.values()))
    try:
        # The leader's vehicle turns right at 0.1 rad/s as its autopilot pleases; its
        # companion only reports it. Two seconds of fixes at 50 Hz, the follower flying too.
        t, setpoints_seen = 1.0, 0
        while t < 3.0:
            chi = 0.1 * (t - 1.0)
            v = 15.0 * np.array([np.cos(chi), np.sin(chi), 0.0])
            leader.fake.heartbeat()
            leader.fake.fix(t, leader.pos0 + v * (t - 1.0), v)
            wait_for(lambda: leader.node.last_fix is not None
                     and abs(leader.node.own_time_s - leader.fake.utc_s(t)) < 1e-6,
                     3.0, "the leader's companion to place its fix", leader.step)
            if t > 1.5:
                follower.fly(t)
                setpoints_seen += 1
            t += 0.02
        # The follower follows vehicle 1 by its bus state...
        assert follower.node.decision.leader_sysid == 1
        assert follower.node.controller.peers[1].seq > 50
        # ...and vehicle 1's companion sent its vehicle no setpoint, no attitude and no
        # command that changes a mode, in any of the ~100 fixes it got.
        leader.fake.poll()
        assert leader.fake.setpoints == [] and leader.fake.attitudes == []
        assert not [c for c in leader.fake.commands if c.command in MODE_SETTERS]
        c = leader.node.all_counters()
        assert c["setpoints_tx"] == 0 and c["offboard_requests"] == 0 and c["in_offboard"] == 0
        assert c["guidance_runs"] == 0 and c["state_tx"] > 50
        def status():
            st = watcher.status(1)
            return st if st is not None and st.counters["state_tx"] > 50 else None
        st = wait_for(status, 5.0, "the leader's status on the bus", leader.step)
        assert st.role == ROLE_MAIN_LEADER and st.counters["setpoints_tx"] == 0
        assert st.counters["offboard_requests"] == 0
        assert setpoints_seen > 50 and len(follower.fake.setpoints) >= setpoints_seen
    finally:
        watcher.close()


def test_the_leaders_link_has_no_steering_half(tmp_path, companions):
    path = _autopilot_scenario(tmp_path, [1])
    node = companions(path, [1])[1].node
    with pytest.raises(AttributeError):
        node.link.send_setpoint(np.zeros(3))
    with pytest.raises(AttributeError):
        node.link.send_attitude(0.0, 0.0, 0.5)
    assert node.link.send_command(mav.MAV_CMD_DO_SET_MODE, (1, 4, 4)) is False
    assert node.link.counters["mode_commands_refused"] == 1
    with pytest.raises(RuntimeError, match="flown by its own autopilot"):
        node.controller.update(0.0, np.zeros(3), np.zeros(3))


def test_keys(tmp_path):
    path = _autopilot_scenario(tmp_path, [1, 2],
                               'kind = "autopilot"\nmission_file = "missions/m.plan"')
    sc = load_companion_scenario(path)
    assert sc.trajectory == AutopilotFlown("missions/m.plan")
    assert sc.mission_file == tmp_path / "missions" / "m.plan"
    assert sc.flown_by_autopilot(1) and not sc.flown_by_autopilot(2)
    bad = {
        'kind = "autopilot"\nspeed_mps = 15.0': "speed_mps: not with kind = 'autopilot'",
        'kind = "straight"\nmission_file = "m.plan"': "mission_file: only with kind = 'autopilot'",
        'kind = "autopilot"\nmission_file = ""': "mission_file = '': expected the path",
        'kind = "autopilot"\nmission_file = 3': "mission_file = 3: expected a string",
    }
    for k, (traj, words) in enumerate(bad.items()):
        folder = tmp_path / str(k)
        folder.mkdir()
        with pytest.raises(ConfigError) as e:
            load_companion_scenario(_autopilot_scenario(folder, [1, 2], traj))
        assert words in str(e.value)
