"""companion.guidance: each behaviour on hand-made geometry, signs, saturation,
degenerate inputs, and point-mass closed loops that prove the structure-forming signs.

Every expected number is worked out by hand from the paper's equations in the comment
above it, not taken from the code.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from companion.guidance import (
    PAPER,
    GuidanceParams,
    Slot,
    azimuth_elevation,
    collision_avoidance,
    distance_adjustment,
    guidance_command,
    saturate,
    slot_from_vector,
    slot_vector,
    structure_forming,
    velocity_alignment,
    velocity_frame_dcm,
    wrap_pi,
)
from messages.config import ConfigError, Section

NORTH_15 = np.array([15.0, 0.0, 0.0])
DEG = math.pi / 180


# ------------------------------------------------------------------ (1)-(2)

def test_distance_adjustment_pulls_in_from_far():
    # L = 0, F = (-30, 40, 0): s_LF = (30, -40, 0), |s| = 50; f1 = 0.2, d_e = 10:
    # |a1| = 0.2 (50 - 10) = 8 along s/|s| = (0.6, -0.8, 0) -> (4.8, -6.4, 0).
    a = distance_adjustment(np.zeros(3), np.array([-30.0, 40.0, 0.0]), 10.0, 0.2)
    assert_allclose(a, [4.8, -6.4, 0.0], atol=1e-12)


def test_distance_adjustment_pushes_out_when_too_close():
    # s_LF = (3, -4, 0), |s| = 5 < d_e = 10: f1 (5 - 10) = -1 times (0.6, -0.8, 0):
    # (-0.6, 0.8, 0), i.e. away from the leader.
    a = distance_adjustment(np.zeros(3), np.array([-3.0, 4.0, 0.0]), 10.0, 0.2)
    assert_allclose(a, [-0.6, 0.8, 0.0], atol=1e-12)


def test_distance_adjustment_with_zero_d_e_is_a_linear_spring_through_zero():
    # d_e = 0: f1 (|s| - 0) s/|s| = f1 s. With f1 = 0.16: s = (1e-12, 0, 0) -> 1.6e-13;
    # s = (2, -1, 0.5) -> (0.32, -0.16, 0.08); s = 0 -> 0 (no 0/0).
    f = np.zeros(3)
    assert_allclose(distance_adjustment(np.array([1e-12, 0, 0]), f, 0.0, 0.16), [1.6e-13, 0, 0], atol=1e-20)
    assert_allclose(distance_adjustment(np.array([2.0, -1.0, 0.5]), f, 0.0, 0.16), [0.32, -0.16, 0.08])
    assert_allclose(distance_adjustment(f, f, 0.0, 0.16), np.zeros(3))


def test_distance_adjustment_at_zero_distance_with_d_e_is_finite():
    assert_allclose(distance_adjustment(np.ones(3), np.ones(3), 10.0, 0.16), np.zeros(3))


# ------------------------------------------------------------------ (3)-(4)

def test_velocity_alignment():
    # v_LF = (15, 0, 0) - (16, 1, -2) = (-1, -1, 2); f2 = 0.5 -> (-0.5, -0.5, 1).
    a = velocity_alignment(NORTH_15, np.array([16.0, 1.0, -2.0]), 0.5)
    assert_allclose(a, [-0.5, -0.5, 1.0])
    assert_allclose(velocity_alignment(NORTH_15, NORTH_15, 0.5), np.zeros(3))


# ------------------------------------------------------------------ (5)-(12)

def test_velocity_frame_of_an_eastbound_leader():
    # chi = 90 deg, gamma = 0 in (8): rows (0, 1, 0), (-1, 0, 0), (0, 0, 1).
    # North of an eastbound leader is its left: (1, 0, 0)^L -> (0, -1, 0)^vL.
    T = velocity_frame_dcm(np.array([0.0, 15.0, 0.0]))
    assert_allclose(T, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert_allclose(T @ [1.0, 0, 0], [0, -1, 0], atol=1e-15)


def test_velocity_frame_of_a_climbing_leader():
    # v = (10, 0, -10): chi = 0, gamma = atan2(10, 10) = 45 deg; (8) with c = s = 1/sqrt 2:
    # rows (c, 0, -s), (0, 1, 0), (s, 0, c); row 1 is v/|v|.
    c = 1 / math.sqrt(2)
    T = velocity_frame_dcm(np.array([10.0, 0.0, -10.0]))
    assert_allclose(T, [[c, 0, -c], [0, 1, 0], [c, 0, c]], atol=1e-15)
    assert_allclose(T @ T.T, np.eye(3), atol=1e-15)


def test_azimuth_elevation_of_the_papers_b2():
    # (29)-(30): s_B1 - s_B2 = (0, 100, -100) - (-20, 95, -90) = (20, 5, -10), B1 north:
    # Az = atan(5/20) = 14.036 deg; El = atan(10 / sqrt(400 + 25)) = atan(0.48507) = 25.877 deg.
    az, el = azimuth_elevation(np.array([20.0, 5.0, -10.0]))
    assert az / DEG == pytest.approx(14.036, abs=1e-3)
    assert el / DEG == pytest.approx(25.877, abs=1e-3)
    # B3 (31): (20, -5, -15): leader seen to the left, Az = -14.036 deg.
    assert azimuth_elevation(np.array([20.0, -5.0, -15.0]))[0] / DEG == pytest.approx(-14.036, abs=1e-3)
    # a follower ahead of its leader sees it behind: Az = 180 deg (atan2, docs/design.md errata).
    assert azimuth_elevation(np.array([-10.0, 0.0, 0.0]))[0] == pytest.approx(math.pi)


def test_slot_vector_round_trip_and_sides():
    # Az_c = +20 deg, El_c = 0, d_e = 10: s_LF = 10 (cos 20, sin 20, 0) = (9.397, 3.420, 0):
    # the follower sits at -s_LF = (-9.397, -3.420, 0): behind and LEFT of the leader.
    s = slot_vector(Slot(10.0, 20 * DEG, 0.0))
    assert_allclose(s, [9.396926, 3.420201, 0.0], atol=1e-6)
    back = slot_from_vector(np.array([3.0, -4.0, -12.0]))  # |s| = 13
    assert back.d_e_m == pytest.approx(13.0)
    assert_allclose(slot_vector(back), [3.0, -4.0, -12.0], atol=1e-12)


def test_wrap_pi():
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)


# ------------------------------------------------------------------ (13)-(18)

P2 = replace(PAPER, f3_mps2_per_rad=2.0, f4_mps2_per_rad=2.0)


def test_structure_forming_azimuth_pushes_towards_the_commanded_side():
    # Leader at 0 flying north, follower 10 m straight behind: s_LF = (10, 0, 0), Az = 0.
    # Az_c = 20 deg = 0.349066 rad; e_Az = (y, -x, 0)/h = (0, -1, 0) (west);
    # a3 = f3 (Az_c - Az) e_Az = 2 * 0.349066 * (0, -1, 0) = (0, -0.698132, 0):
    # to the west, i.e. to the leader's left, where s_LF gets y > 0 and Az grows.
    a = structure_forming(np.zeros(3), np.array([-10.0, 0, 0]), NORTH_15, Slot(10.0, 20 * DEG), P2)
    assert_allclose(a, [0.0, -0.698132, 0.0], atol=1e-6)


def test_structure_forming_azimuth_in_an_eastbound_leaders_frame():
    # Leader flying east, follower 10 m west of it: [s_LF]^vL = (10, 0, 0). Same command as
    # above, (0, -0.698132, 0)^vL, which T^T maps to (0.698132, 0, 0)^L: north = the
    # eastbound leader's left.
    a = structure_forming(np.zeros(3), np.array([0.0, -10.0, 0]), np.array([0.0, 15, 0]),
                          Slot(10.0, 20 * DEG), P2)
    assert_allclose(a, [0.698132, 0.0, 0.0], atol=1e-6)


def test_structure_forming_elevation_pushes_down_for_a_positive_el_cmd():
    # Same follower level behind: El = 0; El_c = +10 deg = 0.174533 rad (leader seen above,
    # so the follower belongs below). a3 = f4 (El_c - El) n = 2 * 0.174533 * (0, 0, 1).
    a = structure_forming(np.zeros(3), np.array([-10.0, 0, 0]), NORTH_15, Slot(10.0, 0.0, 10 * DEG), P2)
    assert_allclose(a, [0.0, 0.0, 0.349066], atol=1e-6)


def test_structure_forming_reduces_both_errors_of_the_papers_b2():
    # B2 at t = 0: Az = 14.04 deg < Az_c = 20: pushed west (e_Az = (5, -20, 0)/20.62,
    # times 2 * 0.10409 rad = (0.0505, -0.2019, 0)); El = 25.88 deg > 0: pushed up by
    # 2 * 0.45165 = 0.9033 m/s^2.
    a = structure_forming(np.array([0.0, 100, -100]), np.array([-20.0, 95, -90]), NORTH_15,
                          Slot(10.0, 20 * DEG), P2)
    assert_allclose(a, [0.0505, -0.2019, -0.9033], atol=1e-3)


def test_structure_forming_is_zero_in_the_slot_and_off_without_d_e():
    slot = Slot(10.0, 20 * DEG, 5 * DEG)
    f = -slot_vector(slot)  # leader at 0, flying north: vL = NED
    assert_allclose(structure_forming(np.zeros(3), f, NORTH_15, slot, P2), np.zeros(3), atol=1e-12)
    assert_allclose(structure_forming(np.zeros(3), np.array([-5.0, 3, 1]), NORTH_15, Slot(0.0), P2),
                    np.zeros(3))


# ------------------------------------------------------------------ (19)-(20)

def test_collision_avoidance_repels_inside_d_n():
    # Neighbour at (3, 4, 0): |s| = 5 < d_N = 10; f_s = 0.5:
    # 0.5 (5 - 10)/5 * (3, 4, 0) = -0.5 (3, 4, 0) = (-1.5, -2, 0), away from it.
    a = collision_avoidance(np.zeros(3), np.array([[3.0, 4.0, 0.0]]), 0.5, 10.0)
    assert_allclose(a, [-1.5, -2.0, 0.0])


def test_collision_avoidance_is_zero_at_and_beyond_d_n_and_sums():
    far = np.array([[0.0, 0.0, 12.0], [10.0, 0.0, 0.0]])  # 12 m and exactly d_N
    assert_allclose(collision_avoidance(np.zeros(3), far, 0.5, 10.0), np.zeros(3))
    assert_allclose(collision_avoidance(np.zeros(3), np.zeros((0, 3)), 0.5, 10.0), np.zeros(3))
    # two symmetric neighbours cancel; adding a third at (0, 0, 8): 0.5 (8-10)/8 * 8 = -1 in z
    sym = np.array([[3.0, 4.0, 0.0], [-3.0, -4.0, 0.0], [0.0, 0.0, 8.0]])
    assert_allclose(collision_avoidance(np.zeros(3), sym, 0.5, 10.0), [0.0, 0.0, -1.0], atol=1e-12)


def test_collision_avoidance_coincident_uses_relative_velocity():
    # s = 0, v_j - v_F = (0, 1, 0): 0.5 (0 - 10) (0, 1, 0) = (0, -5, 0); the neighbour, seeing
    # -(0, 1, 0), gets (0, +5, 0): they separate. Zero relative velocity: zero, finite.
    a = collision_avoidance(np.zeros(3), np.zeros((1, 3)), 0.5, 10.0, np.zeros(3), np.array([[0.0, 1, 0]]))
    assert_allclose(a, [0.0, -5.0, 0.0])
    assert_allclose(collision_avoidance(np.zeros(3), np.zeros((1, 3)), 0.5, 10.0, np.zeros(3),
                                        np.zeros((1, 3))), np.zeros(3))


# ------------------------------------------------------------------ (21)-(23)

def test_saturate_keeps_direction_and_caps():
    # (3, 4, 0), |a| = 5, a_max = 2: 2 (0.6, 0.8, 0) = (1.2, 1.6, 0).
    assert_allclose(saturate(np.array([3.0, 4, 0]), 2.0), [1.2, 1.6, 0.0])
    assert_allclose(saturate(np.array([3.0, 4, 0]), 10.0), [3.0, 4.0, 0.0])
    assert_allclose(saturate(np.array([3.0, 4, 0]), 10.0, a_min=6.0), np.zeros(3))  # dead band
    assert_allclose(saturate(np.zeros(3), 2.0), np.zeros(3))


def test_sum_is_per_behaviour_saturated_then_bounded():
    # Leader 1000 m ahead, same velocity, Az_c = El_c = 0: only a1 = 0.16 (1000 - 10) = 158.4
    # north, capped at a1_max 4; total 4 <= 6. With a_total_max 3: (3, 0, 0).
    args = (np.zeros(3), NORTH_15, np.array([1000.0, 0, 0]), NORTH_15, Slot(10.0))
    out = guidance_command(*args, PAPER)
    assert_allclose(out.behaviours_mps2[0], [4.0, 0, 0])
    assert_allclose(out.a_ned_mps2, [4.0, 0, 0])
    assert out.dist_m == pytest.approx(1000.0)
    out = guidance_command(*args, replace(PAPER, a_total_max_mps2=3.0))
    assert_allclose(out.a_ned_mps2, [3.0, 0, 0])


def test_paper_b2_initial_command_by_hand():
    # Defaults at B2's initial state: s_LF = (20, 5, -10), |s| = 22.9129.
    #  a1 = 0.16 (22.9129 - 10)/22.9129 * s = 0.090171 s = (1.80341, 0.45085, -0.90171)
    #  a2 = 0.6 ((15,0,0) - (16,0,0)) = (-0.6, 0, 0)
    #  a3: Az err 0.349066 - 0.244979 = 0.104087 -> 1.6 * 0.104087 * (5, -20, 0)/20.6155
    #      = (0.040392, -0.161568, 0); El = 25.8769 deg = 0.451634 rad -> 1.6 * -0.451634 = -0.722614 in z
    #  sum = (1.24380, 0.28928, -1.62432), |sum| = 2.0689 < 6.
    out = guidance_command(np.array([-20.0, 95, -90]), np.array([16.0, 0, 0]),
                           np.array([0.0, 100, -100]), NORTH_15, Slot(10.0, 20 * DEG), PAPER)
    assert_allclose(out.behaviours_mps2[0], [1.80341, 0.45085, -0.90171], atol=1e-5)
    assert_allclose(out.behaviours_mps2[2], [0.040392, -0.161568, -0.722614], atol=1e-5)
    assert_allclose(out.a_ned_mps2, [1.24380, 0.28928, -1.62432], atol=1e-4)


# ------------------------------------------------------------------ degenerate

@pytest.mark.parametrize("pos_f, pos_l, vel_l", [
    ((0, 0, 0), (0, 0, 0), (15, 0, 0)),          # zero distance
    ((0, 0, 0), (10, 0, 0), (0, 0, 0)),          # leader not moving
    ((0, 0, 0), (0, 0, -10), (15, 0, 0)),        # leader straight above
    ((0, 0, 0), (0, 0, -10), (0, 0, -15)),       # ... and climbing vertically
    ((0, 0, 0), (0, 0, 0), (0, 0, 0)),           # everything zero
])
def test_degenerate_geometry_is_finite(pos_f, pos_l, vel_l):
    out = guidance_command(np.array(pos_f, float), np.zeros(3), np.array(pos_l, float),
                           np.array(vel_l, float), Slot(10.0, 20 * DEG, 5 * DEG), PAPER,
                           np.array([pos_f], float), np.zeros((1, 3)))
    assert np.isfinite(out.a_ned_mps2).all() and np.isfinite(out.behaviours_mps2).all()
    assert math.isfinite(out.az_rad) and math.isfinite(out.el_rad)


def test_azimuth_term_fades_continuously_near_straight_above():
    # horizontal separation 1 mm < az_taper 0.1 m: the azimuth part is scaled by 0.01, so
    # |a3 - el part| <= f3 * pi * 0.01.
    a = structure_forming(np.array([0.001, 0, -10]), np.zeros(3), NORTH_15, Slot(10.0, 20 * DEG), P2)
    assert math.hypot(a[0], a[1]) <= 2.0 * math.pi * 0.01 + 1e-12


coord = st.floats(-1e4, 1e4, allow_nan=False)
vec = st.tuples(coord, coord, coord).map(np.array)


@settings(max_examples=200, deadline=None)
@given(vec, vec, vec, vec, st.floats(0, 50), st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5))
def test_any_finite_input_gives_a_bounded_finite_command(pf, vf, pl, vl, d_e, az, el):
    p = PAPER
    out = guidance_command(pf, vf / 100, pl, vl / 100, Slot(d_e, az, el), p, pl[None, :] + 1.0, vl[None, :])
    assert np.isfinite(out.a_ned_mps2).all()
    assert np.linalg.norm(out.a_ned_mps2) <= p.a_total_max_mps2 + 1e-9


# ------------------------------------------------------------------ closed loop

def fly(slot, params=PAPER, pf=(-20.0, 95, -90), vf=(16.0, 0, 0), pl=(0.0, 100, -100),
        vl=(15.0, 0, 0), t_end=60.0, dt=0.02):
    """Point-mass double integrator follower (a = command), leader flying straight."""
    pf, vf, pl, vl = (np.array(x, float) for x in (pf, vf, pl, vl))
    hist = []
    for _ in range(int(round(t_end / dt))):
        out = guidance_command(pf, vf, pl, vl, slot, params)
        a = out.a_ned_mps2
        pf, vf, pl = pf + vf * dt + 0.5 * a * dt * dt, vf + a * dt, pl + vl * dt
        hist.append(out)
    return guidance_command(pf, vf, pl, vl, slot, params), hist


@pytest.mark.parametrize("az_deg, el_deg", [(20, 0), (-20, 0), (20, 10), (-45, -15), (0, 0)])
def test_point_mass_follower_converges_to_its_slot(az_deg, el_deg):
    # From B2's initial condition (30): distance 22.9 m, Az 14 deg, El 25.9 deg.
    out, _ = fly(Slot(10.0, az_deg * DEG, el_deg * DEG))
    assert out.dist_m == pytest.approx(10.0, abs=0.1)
    assert out.az_rad / DEG == pytest.approx(az_deg, abs=0.5)
    assert out.el_rad / DEG == pytest.approx(el_deg, abs=0.5)
    assert np.linalg.norm(out.a_ned_mps2) < 1e-3


def test_point_mass_follower_converges_behind_a_climbing_eastbound_leader():
    vl = (0.0, 14.0, -3.0)  # leader climbing ~12 deg heading east
    out, _ = fly(Slot(10.0, -20 * DEG, 5 * DEG), pf=(5.0, -15, 5), vf=(0.0, 15, 0), pl=(0.0, 0, 0), vl=vl)
    assert out.dist_m == pytest.approx(10.0, abs=0.1)
    assert out.az_rad / DEG == pytest.approx(-20, abs=0.5)
    assert out.el_rad / DEG == pytest.approx(5, abs=0.5)


def test_the_papers_literal_sign_drives_the_azimuth_away():
    # (13) taken literally with f3 > 0 is our term with f3 < 0: starting 5 deg off the slot
    # (distance right, velocities equal) the error grows instead of shrinking.
    slot = Slot(10.0, 20 * DEG)
    start = -slot_vector(Slot(10.0, 15 * DEG))
    literal = replace(PAPER, f3_mps2_per_rad=-1.6)
    _, hist = fly(slot, literal, pf=start, vf=(15.0, 0, 0), pl=(0.0, 0, 0), t_end=10.0)
    assert abs(hist[-1].az_rad - slot.az_cmd_rad) > 3 * abs(hist[0].az_rad - slot.az_cmd_rad)
    _, hist = fly(slot, PAPER, pf=start, vf=(15.0, 0, 0), pl=(0.0, 0, 0), t_end=10.0)
    assert abs(hist[-1].az_rad - slot.az_cmd_rad) < 0.5 * abs(hist[0].az_rad - slot.az_cmd_rad)


def test_default_gains_give_a_well_damped_los_response():
    # Along the LOS, e'' = -f1 e - f2 e': wn = 0.4 rad/s, zeta = 0.6/0.8 = 0.75, overshoot
    # exp(-pi zeta / sqrt(1 - zeta^2)) = exp(-3.563) = 2.8 %. Start 1 m too far, straight
    # behind (Az_c = El_c = 0): the distance dips below d_e by 0.028 m at most (< 0.05).
    _, hist = fly(Slot(10.0), pf=(-11.0, 0, 0), vf=(15.0, 0, 0), pl=(0.0, 0, 0), t_end=40.0)
    d = np.array([h.dist_m for h in hist])
    assert 10.0 - d.min() == pytest.approx(0.028, abs=0.01)
    assert abs(d[-1] - 10.0) < 1e-3


# ------------------------------------------------------------------ config

def test_params_from_config_defaults_overrides_and_refusals():
    assert GuidanceParams.from_section(Section({}, "guidance")) == GuidanceParams()
    # Not the paper's: f3, f4 scaled at 10 m and half of B1's reference in front mode;
    # on the leader's path no blend unless asked.
    assert (GuidanceParams().structure_ref_m, GuidanceParams().leader_weight) == (10.0, 0.5)
    on_path = GuidanceParams.from_section(Section({"slot_frame": "leader_path"}, "guidance"))
    assert on_path.leader_weight == 0.0
    asked = {"slot_frame": "leader_path", "leader_weight": 0.3}
    assert GuidanceParams.from_section(Section(asked, "guidance")).leader_weight == 0.3
    p = GuidanceParams.from_section(Section({"f1_per_s2": 0.25, "a3_max_mps2": 4}, "guidance"))
    assert p.f1_per_s2 == 0.25 and p.a_max_mps2 == (4.0, 3.0, 4.0, 5.0)
    with pytest.raises(ConfigError, match="guidance: unknown key.*f1"):
        GuidanceParams.from_section(Section({"f1": 0.2}, "guidance"))
    with pytest.raises(ConfigError, match="a2_min_mps2"):
        GuidanceParams.from_section(Section({"a2_min_mps2": 3.0}, "guidance"))
    with pytest.raises(ConfigError, match="d_n_m"):
        GuidanceParams.from_section(Section({"d_n_m": -1}, "guidance"))
