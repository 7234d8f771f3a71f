"""The watch page's maths (swarm.watch.model) and replay clock on hand-made numbers.

Hand numbers: a slot d_e = 10 m, Az_c = 20 deg, El_c = 0 puts the follower 10 cos 20 =
9.3969 m behind its leader and 10 sin 20 = 3.4202 m to its left (companion.graph: Az_c
> 0 is the leader's left)."""
from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from companion.graph import FormationGraph, VehicleNode
from companion.guidance import Slot
from messages.bus import VehicleState, VehicleStatus
from swarm.watch.feeds import ReplayClock
from swarm.watch.model import (
    BAD_FIX,
    FORMATION,
    HOLD,
    NO_BUS,
    NO_BUS_S,
    Picture,
    Seen,
    closest_pair,
    leader_view,
    moved_counters,
    slot_for,
    to_views,
    vehicle_state,
    view_frame,
)

BEHIND, LEFT = 10 * math.cos(math.radians(20)), 10 * math.sin(math.radians(20))   # 9.3969, 3.4202
SLOT = Slot(10.0, math.radians(20.0), 0.0)


def _graph() -> FormationGraph:
    """B1 main leader; B2 behind B1; B4 behind B2, each at SLOT."""
    return FormationGraph((VehicleNode(1, "B1", None, None), VehicleNode(2, "B2", 1, SLOT),
                           VehicleNode(4, "B4", 2, SLOT)))


def test_view_frame_turns_north_east_into_forward_right():
    east = view_frame([0.0, 15.0, -3.0])          # flying east, climbing: the climb is ignored
    # A point 10 m north of a leader flying east is 10 m to its left: right = -10.
    ne, fr = to_views(np.array([[10.0, 0.0, -50.0]]), [0.0, 0.0, 0.0], east)
    assert ne[0] == pytest.approx([10.0, 0.0])
    assert fr[0] == pytest.approx([0.0, -10.0], abs=1e-12)
    # Flying north-east (45 deg): a point 1 m north is cos 45 forward and sin 45 left.
    _, fr = to_views(np.array([[1.0, 0.0, 0.0]]), [0.0, 0.0, 0.0], view_frame([1.0, 1.0, 0.0]))
    assert fr[0] == pytest.approx([math.sqrt(0.5), -math.sqrt(0.5)])


def test_leader_view_is_the_turn_of_view_frame():
    """The page's turn of north-east points into the leader's frame: flying east, 10 m
    north is 10 m left; flying north-east, 1 m north is cos 45 forward and sin 45 left;
    and it is to_views' (forward, right) for any course."""
    assert leader_view([10.0, 0.0], 90.0)[0] == pytest.approx([0.0, -10.0], abs=1e-12)
    assert leader_view([[1.0, 0.0]], 45.0)[0] == pytest.approx([math.sqrt(0.5), -math.sqrt(0.5)])
    rng = np.random.default_rng(23)
    pts = rng.normal(0.0, 50.0, (20, 3))
    for course in (-170.0, -35.0, 0.0, 12.5, 123.0):
        v = 15.0 * np.array([math.cos(math.radians(course)), math.sin(math.radians(course)), 0.4])
        ne, fr = to_views(pts, [0.0, 0.0, 0.0], view_frame(v))
        assert leader_view(ne, course) == pytest.approx(fr, abs=1e-9)


def test_slot_behind_a_leader_up_the_chain_is_composed():
    g = _graph()
    assert slot_for(g, 4, 2) == SLOT
    composed = slot_for(g, 4, 1)           # B2 lost: B4 flies both slots at once
    assert composed.d_e_m == pytest.approx(20.0)
    assert math.degrees(composed.az_cmd_rad) == pytest.approx(20.0)
    assert slot_for(g, 4, None) is None and slot_for(g, 1, 2) is None and slot_for(g, 9, 1) is None


def test_closest_pair():
    pos = {1: np.array([0.0, 0.0, 0.0]), 5: np.array([3.0, 4.0, 0.0]), 2: np.array([0.0, 0.0, 12.0])}
    assert closest_pair(pos) == (1, 5, pytest.approx(5.0))
    assert closest_pair({1: np.zeros(3)}) is None


def _status(fix="ok", role="follower", leader=1, counters=None) -> VehicleStatus:
    return VehicleStatus(2, 1, 1.8e9, role, leader, (0.1, 0.2, 0.3, 0.0), 0.4, counters or {}, fix)


def test_vehicle_state():
    seen = Seen(2, 1.8e9, np.zeros(3), np.zeros(3), wall_s=100.0, status=_status())
    assert vehicle_state(seen, 100.0 + NO_BUS_S - 0.01, False) == FORMATION
    assert vehicle_state(seen, 100.0 + NO_BUS_S + 0.01, False) == NO_BUS
    seen.status = _status(leader=None)
    assert vehicle_state(seen, 100.0, False) == HOLD
    assert vehicle_state(seen, 100.0, True) == FORMATION      # the main leader has no leader
    seen.status = _status(fix="stale_clock")
    assert vehicle_state(seen, 100.0, False) == BAD_FIX
    seen.status, seen.valid = _status(), False
    assert vehicle_state(seen, 100.0, False) == BAD_FIX
    seen.valid, seen.alive = True, False
    assert vehicle_state(seen, 100.0, False) == NO_BUS


def test_moved_counters_leave_the_steady_ones_out():
    h = deque([(0.0, {"holds": 0, "bus_dropped": 3, "state_tx": 10}),
               (5.0, {"holds": 1, "bus_dropped": 7, "state_tx": 60})])
    assert moved_counters(h, 5.0) == {"holds": 1, "bus_dropped": 4}
    assert moved_counters(deque([h[0]]), 0.0) == {}


def test_picture_frame_of_a_v_flying_east():
    """B1 at the origin flying east; B2 sitting in its slot; B4 1 m north of its own."""
    g = _graph()
    pic = Picture(g, d_n_m=5.0)
    v = np.array([0.0, 15.0, 0.0])
    p1 = np.array([0.0, 0.0, -100.0])
    p2 = p1 + np.array([LEFT, -BEHIND, 0.0])
    p4 = p2 + np.array([LEFT + 1.0, -BEHIND, 0.0])
    seen = {s: Seen(s, 1.8e9, p, v.copy(), wall_s=10.0, status=_status(leader=lead))
            for s, p, lead in ((1, p1, None), (2, p2, 1), (4, p4, 2))}
    seen[1].status = _status(role="main_leader", leader=None)
    f = pic.frame(seen, now_wall_s=10.0)
    assert f["main_leader"] == 1 and f["heading_deg"] == pytest.approx(90.0)
    rows = {r["sysid"]: r for r in f["vehicles"]}
    assert rows[1]["slot"] is None and rows[1]["state"] == FORMATION
    # In the leader's frame B2's slot is BEHIND back and LEFT left; north-up it is north-west.
    assert leader_view(rows[2]["slot"]["ne"], f["heading_deg"])[0] == pytest.approx(
        [-BEHIND, -LEFT], abs=0.006)
    assert rows[2]["slot"]["ne"] == pytest.approx([LEFT, -BEHIND], abs=0.006)
    assert rows[2]["err"]["slot_err_m"] == pytest.approx(0.0, abs=1e-4)
    assert rows[4]["err"]["slot_err_m"] == pytest.approx(1.0, abs=1e-4)
    assert rows[4]["leader_name"] == "B2"
    # Course east = 90 deg north-up, 0 in the leader's frame.
    assert rows[4]["course_deg"] == pytest.approx(90.0)
    assert rows[4]["course_deg"] - f["heading_deg"] == pytest.approx(0.0)
    # Closest: B1-B2, 10 m apart (B2-B4 is hypot(BEHIND, LEFT + 1) = 10.36 m).
    assert (f["closest"]["a"], f["closest"]["b"]) == (1, 2)
    assert f["closest"]["d_m"] == pytest.approx(10.0, abs=1e-3)
    assert f["slot_err_max_m"] == pytest.approx(1.0, abs=1e-3)
    assert f["slot_err_rms_m"] == pytest.approx(math.sqrt(0.5), abs=1e-3)


def test_picture_dead_reckons_older_states_to_the_newest():
    g = _graph()
    pic = Picture(g)
    v = np.array([15.0, 0.0, 0.0])
    seen = {1: Seen(1, 1000.2, np.array([3.0, 0.0, 0.0]), v, 5.0),
            2: Seen(2, 1000.0, np.array([-BEHIND, -LEFT, 0.0]), v, 5.0)}
    f = pic.frame(seen, 5.0)
    # B2's state is 0.2 s older: it has flown 15 * 0.2 = 3 m since, and so sits in its slot.
    rows = {r["sysid"]: r for r in f["vehicles"]}
    assert rows[2]["pos_ned_m"][0] == pytest.approx(3.0 - BEHIND, abs=0.006)
    assert rows[2]["err"]["slot_err_m"] == pytest.approx(0.0, abs=1e-3)


def test_replay_clock():
    c = ReplayClock(60.0, now_s=100.0, speed=2.0)
    assert c.t(105.0) == pytest.approx(10.0)
    c.pause(105.0)
    assert c.t(200.0) == pytest.approx(10.0)
    c.seek(50.0, 200.0)
    assert c.t(300.0) == pytest.approx(50.0)          # paused: stays
    c.play(300.0)
    assert c.t(303.0) == pytest.approx(56.0)
    assert c.t(400.0) == pytest.approx(60.0)          # clamped at the end
    c.seek(-5.0, 400.0)
    assert c.t(400.0) == 0.0
    with pytest.raises(ValueError):
        c.set_speed(0.0, 400.0)
    with pytest.raises(ValueError):
        c.seek(math.nan, 400.0)


def test_peek_state_reads_a_signed_frame_it_cannot_check():
    """What a watcher without the key draws, unverified: the state's content; never a
    frame that breaks the contract otherwise (a bad CRC, another swarm)."""
    import os

    from messages.bus import decode_state, encode_state, peek_state
    from messages.signing import BusSigner
    st = VehicleState(3, 7, 1.8e9, (1.0, 2.0, -100.0), (15.0, 0.0, 0.0), 47.39, 8.54, 500.0)
    signed = encode_state(st, "sw", BusSigner(os.urandom(32)))
    assert decode_state(signed, "sw") is None                # no key: not to be trusted...
    seen = peek_state(signed, "sw")                          # ...but drawn
    assert seen is not None and seen.sysid == 3 and seen.pos_ned_m == pytest.approx((1.0, 2.0, -100.0))
    assert peek_state(signed, "other") is None                # another swarm's tag
    broken = bytearray(signed)
    broken[12] ^= 0x01                                         # a payload byte: the CRC fails
    assert peek_state(bytes(broken), "sw") is None
    assert peek_state(b"\xfd" + bytes(40), "sw") is None
