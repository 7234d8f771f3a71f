"""companion.path_slot: slots on the leader's past track, against circle geometry worked
by hand, and the paper's slot (8)-(12) in straight flight."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.guidance import PAPER, Slot, slot_vector, structure_forming, velocity_frame_dcm
from companion.path_slot import Track, along_track_delay_s, slot_on_track

V, R = 15.0, 63.0
W = V / R                                       # right turn, rad/s
AZ = math.radians(20.0)
X, Y = 10.0 * math.cos(AZ), 10.0 * math.sin(AZ)  # 9.397 m behind, 3.420 m to the side


def circle(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading north at t = 0 from the origin, turning right about (0, R)."""
    th = W * t
    return (np.array([R * math.sin(th), R - R * math.cos(th), -100.0]),
            V * np.array([math.cos(th), math.sin(th), 0.0]))


def filled(f, t_end: float = 20.0, dt: float = 0.02) -> Track:
    tr = Track(horizon_s=100.0)
    for k in range(int(round(t_end / dt)) + 1):
        tr.add(k * dt, *f(k * dt))
    return tr


def test_a_slot_outside_a_turn_is_on_the_parallel_circle_behind_the_leader():
    # Az_c > 0 is the leader's left: outside a right turn. The slot is x/R radians back
    # along the leader's circle, at radius R + y, moving at V (R + y) / R, and
    # accelerating towards the centre at (that speed)^2 / (R + y).
    p, v, a = slot_on_track(filled(circle), 10.0, Slot(10.0, AZ))
    th, r_out = W * 10.0 - X / R, R + Y
    speed = V * r_out / R
    assert_allclose(p, [r_out * math.sin(th), R - r_out * math.cos(th), -100.0], atol=1e-6)
    assert_allclose(v, speed * np.array([math.cos(th), math.sin(th), 0.0]), atol=1e-3)
    assert_allclose(a, speed ** 2 / r_out * np.array([-math.sin(th), math.cos(th), 0.0]), atol=2e-3)
    # Inside (Az_c < 0): radius R - y, slower.
    _, v_in, _ = slot_on_track(filled(circle), 10.0, Slot(10.0, -AZ))
    assert np.linalg.norm(v_in) == pytest.approx(V * (R - Y) / R, abs=1e-3)


def test_a_previewed_acceleration_keeps_a_steady_turn_exact():
    # In a steady turn the slot's acceleration seen in its own frame does not change, so
    # looking 0.5 s ahead must give the same vector as now.
    tr = filled(circle)
    a_now = slot_on_track(tr, 10.0, Slot(10.0, AZ))[2]
    a_ahead = slot_on_track(tr, 10.0, Slot(10.0, AZ), preview_s=0.5)[2]
    assert_allclose(a_ahead, a_now, atol=2e-3)


def test_straight_flight_gives_the_papers_slot():
    def line(t):
        u = np.array([math.cos(0.3), math.sin(0.3), -0.05])
        return np.array([5.0, -2.0, -100.0]) + V * t * u, V * u
    slot = Slot(10.0, AZ, math.radians(5.0))
    p, v, a = slot_on_track(filled(line), 10.0, slot)
    p_l, v_l = line(10.0)
    # (9)-(12): the follower in its slot sits at s_L - T^T [s_LF]^vL.
    assert_allclose(p, p_l - velocity_frame_dcm(v_l).T @ slot_vector(slot), atol=1e-9)
    assert_allclose(v, v_l, atol=1e-9)
    assert_allclose(a, np.zeros(3), atol=1e-9)


def test_past_the_newest_sample_the_track_turns_on_as_the_leader_turned():
    # The circle is a coordinated turn (R, W constant): a second past the newest
    # sample the track is where the circle is, R sin(W t), R (1 - cos W t), and moving
    # along it, not dead-reckoned straight off it (which would be ~ V W / 2 = 1.8 m out).
    tr = filled(circle, t_end=2.0)
    assert tr.turn_rate_rps == pytest.approx(W, rel=1e-9)
    p, v = tr.at(3.0)
    p3, v3 = circle(3.0)
    assert_allclose(p, p3, atol=1e-9)
    assert_allclose(v, v3, atol=1e-9)
    # A straight track is dead-reckoned: the coordinated turn at rate 0.
    line = filled(lambda t: (np.array([V * t, 0.0, -100.0]), np.array([V, 0.0, 0.0])), t_end=2.0)
    assert line.turn_rate_rps == 0.0
    assert_allclose(line.at(2.5)[0], [V * 2.5, 0.0, -100.0], atol=1e-12)


def test_a_slot_in_a_turn_holds_when_the_newest_leader_state_is_late():
    # The follower abeam (x = 0: its slot is "now" on the leader's track) with the
    # newest sample 0.15 s old, as over a radio: the slot is the one an instant bus
    # gives, on the circle, its acceleration the steady turn's centripetal V W.
    slot = Slot(6.0, math.radians(90.0), 0.0)        # 6 m to the leader's left, abeam
    fresh, late = filled(circle, t_end=10.0), filled(circle, t_end=9.85)
    for got, want in zip(slot_on_track(late, 10.0, slot), slot_on_track(fresh, 10.0, slot)):
        assert_allclose(got, want, atol=1e-6)
    a = slot_on_track(late, 10.0, slot)[2]
    # The slot 6 m outside a right turn of radius R: radius R + 6, rate W.
    assert np.linalg.norm(a[:2]) == pytest.approx((R + 6.0) * W * W, rel=1e-3)


def test_track_interpolation_is_exact_for_a_cubic_and_takes_late_samples_in_order():
    # Cubic Hermite through position and velocity reproduces any cubic exactly.
    def cubic(t):
        return (np.array([t ** 3, 2 * t ** 2, -t]), np.array([3 * t ** 2, 4 * t, -1.0]))
    tr = Track(horizon_s=10.0)
    for t in (0.0, 0.5, 1.5):
        tr.add(t, *cubic(t))
    tr.add(1.0, *cubic(1.0))                      # late: put in its place by its time
    tr.add(1.0, *cubic(0.0))                      # a second one at 1.0 s: ignored
    assert tr.t == [0.0, 0.5, 1.0, 1.5]
    assert_allclose(tr.at(0.8)[0], cubic(0.8)[0], atol=1e-12)
    assert_allclose(tr.at(1.2)[0], cubic(1.2)[0], atol=1e-12)
    with pytest.raises(ValueError):
        Track(1.0).at(0.0)


def test_track_forgets_samples_older_than_its_horizon():
    tr = Track(horizon_s=1.0)
    for k in range(500):
        tr.add(k * 0.02, np.zeros(3), np.ones(3))
    assert tr.t[0] >= tr.t[-1] - 2.0 and tr.t[-1] == pytest.approx(9.98)


def test_along_track_delay_is_distance_over_speed():
    assert along_track_delay_s(Slot(10.0, AZ), 15.0) == pytest.approx(X / 15.0)


def test_scaled_structure_gains_give_the_same_pull_per_metre_at_any_distance():
    # A follower 2 m to the side of its slot, at 10 m and at 100 m behind a leader flying
    # north. The paper's constant angle gains pull 10x less at 100 m (the angle is a
    # tenth); with structure_ref_m = 10 m both pull the same.
    def a3(d_e, params):
        leader = np.array([0.0, 0.0, -100.0])
        follower = leader - np.array([d_e, 2.0, 0.0])        # slot straight behind, 2 m west
        return structure_forming(leader, follower, np.array([15.0, 0.0, 0.0]), Slot(d_e), params)
    paper = PAPER
    scaled = replace(PAPER, structure_ref_m=10.0)
    # By hand: Az = atan2(2, d) for s_LF = (d, 2, 0); a3 = f3 (0 - Az) e_Az, e_Az = (y, -x)/h.
    for d_e in (10.0, 100.0):
        az = math.atan2(2.0, d_e)
        h = math.hypot(d_e, 2.0)
        expected = 1.6 * (0.0 - az) * np.array([2.0 / h, -d_e / h, 0.0])
        assert_allclose(a3(d_e, paper), expected, atol=1e-12)
        assert_allclose(a3(d_e, scaled), expected * d_e / 10.0, atol=1e-12)
    assert a3(100.0, scaled)[1] == pytest.approx(a3(10.0, scaled)[1], rel=0.05)


# ------------------------------------------------------------------ in the controller

def _controller(**params):
    from companion.controller import FormationController
    from companion.graph import load_graph
    doc = {"formation": {"d_e_m": 10.0}, "vehicles": [
        {"sysid": 1, "name": "B1"}, {"sysid": 2, "name": "B2", "leader": 1, "az_cmd_deg": 20.0}]}
    return FormationController(2, load_graph(doc), replace(PAPER, **params), None, 0.5)


def _feed(c, f, t_end: float, turn_rate_rps: float = W):
    """B1's states at 50 Hz along f, each with the turn rate its companion would send."""
    from messages.bus import VehicleState
    for k in range(int(round(t_end / 0.02)) + 1):
        p, v = f(k * 0.02)
        c.on_state(VehicleState(1, k + 1, k * 0.02, p, v, 0.0, 0.0, 100.0,
                                turn_rate_rps=turn_rate_rps))


def test_a_follower_in_its_path_slot_through_a_steady_turn_commands_the_slots_motion():
    # B2 exactly in its slot on B1's circle, with the slot's velocity: the only command
    # left is the slot's own centripetal acceleration, speed^2 / (R + y) (see above).
    c = _controller(slot_frame="leader_path")
    _feed(c, circle, 10.0)
    th, r_out = W * 10.0 - X / R, R + Y
    speed = V * r_out / R
    pos = np.array([r_out * math.sin(th), R - r_out * math.cos(th), -100.0])
    vel = speed * np.array([math.cos(th), math.sin(th), 0.0])
    d = c.update(10.0, pos, vel)
    assert_allclose(d.accel_ned_mps2, speed ** 2 / r_out * np.array([-math.sin(th), math.cos(th), 0.0]),
                    atol=0.02)
    assert d.leader_sysid == 1 and d.guidance.dist_m == pytest.approx(
        math.dist(pos, circle(10.0)[0]))


def test_the_papers_slot_in_the_same_turn_is_off_the_circle():
    # The paper's (8) fixes the slot in B1's CURRENT frame: X straight back along B1's
    # tangent and Y out. On the circle of radius R + Y instead, the slot sits
    # theta = X / R back. In B1's frame (along the tangent t, outward n) the circle
    # slot is at ((R + Y) sin(theta), (R + Y) cos(theta) - R): theta = 0.14916 rad,
    # 66.420 * 0.14861 = 9.870 m back and 66.420 * 0.98890 - 63 = 2.683 m out, against
    # the paper's 9.397 m back and 3.420 m out: 0.876 m apart.
    th = X / R
    back, out = (R + Y) * math.sin(th), (R + Y) * math.cos(th) - R
    assert (back, out) == (pytest.approx(9.870, abs=1e-3), pytest.approx(2.683, abs=1e-3))
    tr = filled(circle)
    p_path = slot_on_track(tr, 10.0, Slot(10.0, AZ))[0]
    p_l, v_l = circle(10.0)
    p_paper = p_l - velocity_frame_dcm(v_l).T @ slot_vector(Slot(10.0, AZ))
    assert math.dist(p_path, p_paper) == pytest.approx(math.hypot(back - X, out - Y), abs=1e-3)
    assert math.hypot(back - X, out - Y) == pytest.approx(0.876, abs=1e-3)


def test_predecessor_and_leader_blend_in_straight_flight_keeps_the_v():
    # In a straight V every vehicle's slot to B1 and to its own leader agree, so the
    # blend commands nothing for a follower in its slot.
    from companion.controller import FormationController
    from companion.graph import load_graph
    from messages.bus import VehicleState
    doc = {"formation": {"d_e_m": 10.0}, "vehicles": [
        {"sysid": 1}, {"sysid": 2, "leader": 1, "az_cmd_deg": 20.0},
        {"sysid": 4, "leader": 2, "az_cmd_deg": 20.0}]}
    north = np.array([15.0, 0.0, 0.0])
    for frame in ("leader_velocity", "leader_path"):
        c = FormationController(4, load_graph(doc), replace(PAPER, slot_frame=frame, leader_weight=0.5),
                                None, 0.5)
        for k in range(200):
            t = k * 0.02
            c.on_state(VehicleState(1, k + 1, t, np.array([15 * t, 0.0, -100.0]), north, 0, 0, 100))
            c.on_state(VehicleState(2, k + 1, t, np.array([15 * t - X, -Y, -100.0]), north, 0, 0, 100))
        d = c.update(199 * 0.02, np.array([15 * 199 * 0.02 - 2 * X, -2 * Y, -100.0]), north)
        assert_allclose(d.accel_ned_mps2, np.zeros(3), atol=1e-6)


def test_own_turn_rate_is_the_course_change_over_the_window():
    # 15 m/s in a steady right turn at 0.24 rad/s (20 deg of bank), fixes at 50 Hz: the
    # course swept between fixes 0.2 s apart is 0.048 rad, the rate 0.24 rad/s exactly.
    from companion.path_slot import TurnRate
    w, est = 0.24, TurnRate()
    assert est.rate() == 0.0                          # nothing yet: straight
    for k in range(60):
        t = 100.0 + 0.02 * k
        est.add(t, (15.0 * math.cos(w * 0.02 * k), 15.0 * math.sin(w * 0.02 * k), 0.0))
    assert est.rate() == pytest.approx(w, abs=1e-9)
    # Turning left, the sign flips; a course reversed between two fixes is no turn a
    # plane makes, and the contract's bound holds (messages.bus.MAX_TURN_RATE_RPS).
    left = TurnRate()
    for k in range(30):
        left.add(0.02 * k, (15.0 * math.cos(-w * 0.02 * k), 15.0 * math.sin(-w * 0.02 * k), 0.0))
    assert left.rate() == pytest.approx(-w, abs=1e-9)
    flip = TurnRate()
    flip.add(0.0, (15.0, 0.01, 0.0))
    flip.add(0.02, (-15.0, 0.01, 0.0))
    assert flip.rate() == 3.0
    slow = TurnRate()                                 # under MIN_SPEED_MPS: no course
    slow.add(0.0, (0.5, 0.0, 0.0))
    slow.add(0.2, (0.0, 0.5, 0.0))
    assert slow.rate() == 0.0


def test_the_track_predicts_at_the_turn_rate_its_newest_state_carries():
    # Two samples of a leader flying straight north at 15 m/s, the newest saying it turns
    # right at 0.3 rad/s (it has just rolled in): 0.5 s past it the track is on the arc
    # of radius 50 m, 0.15 rad round (north 50 sin 0.15, east 50 (1 - cos 0.15)), where
    # its own estimate from the two straight samples would say straight on.
    own, told = Track(5.0), Track(5.0)
    for tr, w in ((own, None), (told, 0.3)):
        tr.add(10.0, (0.0, 0.0, -100.0), (15.0, 0.0, 0.0), w)
        tr.add(10.2, (3.0, 0.0, -100.0), (15.0, 0.0, 0.0), w)
    assert own.predicted(10.7)[0] == pytest.approx((10.5, 0.0, -100.0))
    p, v = told.predicted(10.7)
    assert p == pytest.approx((3.0 + 50 * math.sin(0.15), 50 * (1 - math.cos(0.15)), -100.0))
    assert v == pytest.approx((15 * math.cos(0.15), 15 * math.sin(0.15), 0.0))
    # A late sample put in its place does not change the newest's rate.
    told.add(10.1, (1.5, 0.0, -100.0), (15.0, 0.0, 0.0), 0.0)
    assert told.turn_rate_rps == 0.3


def test_the_track_predicts_a_speed_change_it_saw():
    # Samples every 0.02 s of a leader flying north, slowing at 1 m/s^2 from 15 m/s at
    # t = 10 s: the speed fell 0.2 m/s over the 0.2 s window, so 0.5 s past the newest
    # (t = 11, 14 m/s, at 15 - 0.5 = 14.5 m on) it is 14 * 0.5 - 0.5 * 0.25 = 6.875 m
    # further, at 13.5 m/s (the coordinated turn alone: 7 m, at 14 m/s).
    tr = Track(5.0)
    for k in range(51):
        t = 10.0 + 0.02 * k
        tr.add(t, (15.0 * (t - 10.0) - 0.5 * (t - 10.0) ** 2, 0.0, -100.0),
               (15.0 - (t - 10.0), 0.0, 0.0), 0.0)
    assert tr.speed_rate_mps2 == pytest.approx(-1.0)
    p, v = tr.predicted(11.5)
    assert p == pytest.approx((14.5 + 6.875, 0.0, -100.0))
    assert v == pytest.approx((13.5, 0.0, 0.0))


def _leader_turning_at_9_5(t: float) -> tuple[tuple, tuple]:
    """North at 15 m/s from the origin, turning right at 0.2 rad/s (R = 75 m) from 9.5 s."""
    if t <= 9.5:
        return (15.0 * t, 0.0, -100.0), (15.0, 0.0, 0.0)
    th = 0.2 * (t - 9.5)
    return ((142.5 + 75.0 * math.sin(th), 75.0 * (1.0 - math.cos(th)), -100.0),
            (15.0 * math.cos(th), 15.0 * math.sin(th), 0.0))


def test_past_its_newest_state_a_follower_moves_as_its_slot_on_its_own_leaders_track():
    # A follower flies 15 m straight behind its leader (Slot(15): where the leader was
    # 1 s ago). Its newest state is at t = 10 s, in its slot: (135, 0), flying north,
    # while the leader's track reaches t = 11 s and has turned right at 0.2 rad/s since
    # 9.5 s. At t = 11 the follower's slot is where the leader was at t = 10, 0.1 rad
    # round the circle: (142.5 + 75 sin 0.1, 75 (1 - cos 0.1)) = (149.988, 0.375), flying
    # 15 (cos 0.1, sin 0.1); the coordinated turn of its own straight states says
    # (150, 0) flying north.
    leader, follower = Track(5.0), Track(5.0)
    for k in range(551):
        t = 0.02 * k
        leader.add(t, *_leader_turning_at_9_5(t), 0.0 if t <= 9.5 else 0.2)
        if t <= 10.0 + 1e-9:
            follower.add(t, *_leader_turning_at_9_5(t - 1.0), 0.0)
    assert follower.predicted(11.0)[0] == pytest.approx((150.0, 0.0, -100.0))
    follower.lead = (leader, Slot(15.0), 1.0)
    assert follower.off_slot_m() == pytest.approx(0.0, abs=1e-6)
    p, v = follower.predicted(11.0)
    assert p == pytest.approx((142.5 + 75 * math.sin(0.1), 75 * (1 - math.cos(0.1)), -100.0),
                              abs=1e-3)
    assert v == pytest.approx((15 * math.cos(0.1), 15 * math.sin(0.1), 0.0), abs=1e-3)
    # 8 m to the side of its slot it is rejoining, not flying it: the coordinated turn
    # of its own states again (path_slot.IN_SLOT_M = 5 m).
    off = Track(5.0)
    for t, p0, v0 in zip(follower.t, follower.pos, follower.vel):
        off.add(t, (p0[0], p0[1] + 8.0, p0[2]), v0, 0.0)
    off.lead = follower.lead
    assert off.off_slot_m() == pytest.approx(8.0, abs=1e-6)
    assert off.predicted(11.0)[0] == pytest.approx((150.0, 8.0, -100.0))


def test_the_track_predicts_the_change_of_the_turn_rate_its_states_carry():
    # A leader flying north at 15 m/s rolls in: its states carry a turn rate growing at
    # 0.5 rad/s^2, 0.2 rad/s at the newest (t = 10.4 s). 0.4 s past it the heading has
    # turned 0.2 * 0.4 + 0.5 * 0.4^2 / 2 = 0.12 rad: the track turns at the mean rate
    # 0.3 rad/s, on the 50 m arc, and flies 15 (cos 0.12, sin 0.12). Held at the newest
    # rate it would have turned 0.08 rad only.
    tr = Track(5.0)
    for k in range(21):
        t = 10.0 + 0.02 * k
        tr.add(t, (15.0 * (t - 10.4), 0.0, -100.0), (15.0, 0.0, 0.0), 0.5 * (t - 10.0))
    assert tr.turn_accel_rps2 == pytest.approx(0.5)
    p, v = tr.predicted(10.8)
    assert v == pytest.approx((15 * math.cos(0.12), 15 * math.sin(0.12), 0.0))
    assert p == pytest.approx((50 * math.sin(0.12), 50 * (1 - math.cos(0.12)), -100.0))
