"""FormationController: leader choice up the chain, hold, sequence numbers, liveliness."""
from __future__ import annotations

import math

import numpy as np

from companion.controller import GUIDANCE_FORMATION, GUIDANCE_HOLD, FormationController
from companion.graph import load_graph
from companion.guidance import PAPER
from companion.trajectory import StraightLevel
from messages.bus import VehicleState

# B1 main leader; B2 follows B1 at 10 m, Az +20; B4 follows B2 at 10 m, Az +20.
DOC = {"formation": {"d_e_m": 10.0}, "vehicles": [
    {"sysid": 1, "name": "B1"},
    {"sysid": 2, "name": "B2", "leader": 1, "az_cmd_deg": 20.0},
    {"sysid": 4, "name": "B4", "leader": 2, "az_cmd_deg": 20.0}]}
NORTH = np.array([15.0, 0.0, 0.0])


def _state(sysid, seq, t, pos):
    return VehicleState(sysid, seq, t, np.array(pos, float), NORTH.copy(), 0.0, 0.0, 100.0)


def _b4(max_age=0.5):
    return FormationController(4, load_graph(DOC), PAPER, None, max_age)


def test_follows_its_own_leader_while_it_is_fresh():
    c = _b4()
    c.on_state(_state(1, 1, 10.0, [0, 0, -100]))
    c.on_state(_state(2, 1, 10.0, [-9.4, -3.4, -100]))
    d = c.update(10.2, np.array([-18.8, -6.8, -100.0]), NORTH)
    assert d.mode == GUIDANCE_FORMATION and d.leader_sysid == 2
    # B2's state is 0.2 s old: dead-reckoned 3 m north, so B4 sits 3 m behind its slot
    # and is pulled forward: the north component of the command is positive.
    assert d.accel_ned_mps2[0] > 0


def test_a_leader_state_newer_than_our_fix_is_dead_reckoned_back_to_our_time():
    # B2's state is stamped 0.2 s after B4's fix (its host's clock a little ahead): at
    # B4's time B2 was 15 m/s x 0.2 s = 3 m further south. B4 sits exactly at the slot
    # of that point, s_LF = 10 (cos 20, sin 20, 0) = (9.397, 3.420, 0) behind it, at B2's
    # velocity: no distance, bearing or speed error, so no command.
    c = _b4()
    c.on_state(_state(1, 1, 10.2, [9.4, 3.4, -100]))
    c.on_state(_state(2, 1, 10.2, [-9.4, -3.4, -100]))
    s_lf = 10.0 * np.array([math.cos(math.radians(20)), math.sin(math.radians(20)), 0.0])
    own = np.array([-9.4 - 3.0, -3.4, -100.0]) - s_lf
    d = c.update(10.0, own, NORTH)
    assert d.mode == GUIDANCE_FORMATION and d.leader_sysid == 2
    np.testing.assert_allclose(d.accel_ned_mps2, 0.0, atol=1e-9)


def test_stale_leader_is_replaced_by_its_leader_at_the_composed_slot():
    c = _b4(max_age=0.5)
    c.on_state(_state(1, 1, 10.0, [0, 0, -100]))
    c.on_state(_state(2, 1, 9.0, [-9.4, -3.4, -100]))
    c.on_state(_state(1, 2, 10.5, [7.5, 0, -100]))
    d = c.update(10.5, np.array([-11.3, -6.8, -100.0]), NORTH)
    # B2's state is 1.5 s old (> 0.5 s): B4 follows B1 at twice the 10 m, +20 deg step:
    # s_LF = 20 (cos 20, sin 20, 0) = (18.79, 6.84, 0), so B4's slot is B1 - s_LF.
    assert d.leader_sysid == 1
    assert abs(d.guidance.dist_m - math.hypot(7.5 + 11.3, 6.8)) < 1e-9
    assert c.counters.leader_switches == 1
    slot = c._slots[1]
    assert abs(slot.d_e_m - 20.0) < 1e-9 and abs(math.degrees(slot.az_cmd_rad) - 20.0) < 1e-9


def test_no_live_leader_holds_course_altitude_and_speed():
    c = _b4()
    vel = np.array([14.0, 1.0, 0.5])
    d = c.update(5.0, np.array([0.0, 0.0, -100.0]), vel)
    assert d.mode == GUIDANCE_HOLD and d.leader_sysid is None
    # The hold target is the velocity it had, level: (14, 1, 0); so only the vertical
    # component (0.5 m/s down) is corrected: a2 = f2 (0 - 0.5) upward, a1 = 0.
    np.testing.assert_allclose(d.accel_ned_mps2, [0.0, 0.0, -0.6 * 0.5], atol=1e-12)


def test_old_and_repeated_sequence_numbers_are_ignored():
    c = _b4()
    assert c.on_state(_state(2, 5, 1.0, [0, 0, -100]))
    assert not c.on_state(_state(2, 5, 1.0, [0, 0, -100]))     # replay
    assert not c.on_state(_state(2, 4, 0.9, [50, 0, -100]))    # out of order
    assert not c.on_state(_state(4, 9, 1.0, [0, 0, -100]))     # our own sysid
    assert not c.on_state(_state(7, 1, 1.0, [0, 0, -100]))     # not in the graph
    assert (c.counters.states_accepted, c.counters.states_stale,
            c.counters.states_ignored) == (1, 2, 2)


def test_vanished_token_drops_the_leader_and_a_new_token_starts_it_afresh():
    c = _b4()
    c.on_state(_state(1, 1, 1.0, [0, 0, -100]))
    c.on_state(_state(2, 50, 1.0, [-9.4, -3.4, -100]))
    c.on_liveliness(2, False)
    c.on_state(_state(2, 51, 1.0, [-9.4, -3.4, -100]))         # queued before the DELETE
    assert c.update(1.0, np.array([-18.8, -6.8, -100.0]), NORTH).leader_sysid == 1
    c.on_liveliness(2, True)                                   # restarted: seq from 1
    assert c.on_state(_state(2, 1, 1.1, [-8.0, -3.4, -100]))
    assert c.update(1.1, np.array([-18.8, -6.8, -100.0]), NORTH).leader_sysid == 2


def test_main_leader_flies_the_virtual_leader():
    c = FormationController(1, load_graph(DOC), PAPER,
                            StraightLevel((0.0, 0.0, -100.0), 15.0, 0.0))
    c.start_utc_s = 1_767_225_600.0            # the formation engaged then (UTC)
    t2 = 1_767_225_602.0
    # On the path, at its speed: nothing to correct.
    d = c.update(t2, np.array([30.0, 0.0, -100.0]), NORTH)
    np.testing.assert_allclose(d.accel_ned_mps2, 0.0, atol=1e-12)
    # 1 m east of it: a1 = f1 s = 0.16 * (0, -1, 0).
    d = c.update(t2, np.array([30.0, 1.0, -100.0]), NORTH)
    np.testing.assert_allclose(d.accel_ned_mps2, [0.0, -0.16, 0.0], atol=1e-12)


def test_main_leader_virtual_leader_starts_at_its_first_fix_without_an_engage_time():
    # UTC clock: the virtual leader's t = 0 is the first own fix (the formation engaged).
    c = FormationController(1, load_graph(DOC), PAPER,
                            StraightLevel((0.0, 0.0, -100.0), 15.0, 0.0))
    d = c.update(1_767_225_600.5, np.array([0.0, 0.0, -100.0]), NORTH)
    np.testing.assert_allclose(d.accel_ned_mps2, 0.0, atol=1e-12)
    assert c.start_utc_s == 1_767_225_600.5
    # 2 s later the virtual leader is 30 m north of the start.
    d = c.update(1_767_225_602.5, np.array([30.0, 0.0, -100.0]), NORTH)
    np.testing.assert_allclose(d.accel_ned_mps2, 0.0, atol=1e-9)


def test_a_peer_state_from_the_future_is_not_live():
    # A leader whose clock stepped 10 s ahead publishes states 10 s "newer" than ours:
    # dead-reckoning would never age them out, so beyond max_state_age_s either way
    # they are not followed.
    c = FormationController(2, load_graph(DOC), PAPER, max_state_age_s=0.5)
    t = 1_767_225_610.0
    assert c.on_state(_state(1, 1, t + 10.0, [10.0, 0.0, -100.0]))
    assert c.live_state(1, t) is None and c.live_state(1, t + 9.6) is not None
    assert c.update(t, np.array([0.0, 0.0, -100.0]), NORTH).mode == "hold"
