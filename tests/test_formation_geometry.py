"""companion.formation_geometry: the reports' formation errors over rows, checked by hand
and against companion.law's plain functions row by row."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion import law
from companion.formation_geometry import (
    relative_to_leader,
    slot_errors,
    slot_points,
    velocity_frames,
    wrap_pi,
)
from companion.guidance import Slot, slot_vector

BEHIND, LEFT = 10 * math.cos(math.radians(20)), 10 * math.sin(math.radians(20))   # 9.3969, 3.4202
SLOT = Slot(10.0, math.radians(20.0), 0.0)


def _slot(leader, vel, slot=SLOT):
    T = velocity_frames(np.array([vel], float))
    return slot_points(np.array([leader], float), T, slot_vector(slot))[0]


def _errors(pos, leader, vel, slot=SLOT):
    dist, az, el, _ = relative_to_leader(np.array([leader], float), np.array([pos], float),
                                         np.array([vel], float))
    e_d, e_az, e_el = slot_errors(dist, az, el, slot.d_e_m, slot.az_cmd_rad, slot.el_cmd_rad)
    return dist[0], math.degrees(az[0]), e_d[0], math.degrees(e_az[0]), math.degrees(e_el[0])


def test_slot_position_behind_and_left_of_the_leader():
    assert _slot([100.0, 50.0, -80.0], [15.0, 0.0, 0.0]) == pytest.approx(
        [100.0 - BEHIND, 50.0 - LEFT, -80.0])
    # Flying east, behind is west and left is north.
    assert _slot([0.0, 0.0, 0.0], [0.0, 15.0, 0.0]) == pytest.approx([LEFT, -BEHIND, 0.0])
    # El_c = 30 deg puts it 10 sin 30 = 5 m below (NED down +), 10 cos 30 along the ground.
    low = _slot([0.0, 0.0, 0.0], [15.0, 0.0, 0.0], Slot(10.0, 0.0, math.radians(30.0)))
    assert low == pytest.approx([-10 * math.cos(math.radians(30.0)), 0.0, 5.0])


def test_errors_in_the_slot_one_metre_behind_it_and_above_it():
    leader, vel = [0.0, 0.0, -100.0], [15.0, 0.0, 0.0]
    slot = _slot(leader, vel)
    dist, az, e_d, e_az, _ = _errors(slot, leader, vel)
    assert (e_d, e_az, az) == pytest.approx((0.0, 0.0, 20.0), abs=1e-9)
    # s_LF = (BEHIND + 1, LEFT, 0): |s| = hypot(10.3969, 3.4202) = 10.9450 m, Az = atan(3.4202 / 10.3969).
    dist, az, e_d, e_az, _ = _errors(slot + [-1.0, 0.0, 0.0], leader, vel)
    assert dist == pytest.approx(math.hypot(BEHIND + 1, LEFT))
    assert e_d == pytest.approx(math.hypot(BEHIND + 1, LEFT) - 10.0)
    assert e_az == pytest.approx(math.degrees(math.atan2(LEFT, BEHIND + 1)) - 20.0)
    # 2 m above the slot: El of s_LF = atan2(-2, 10) below zero (the follower is above).
    assert _errors(slot + [0.0, 0.0, -2.0], leader, vel)[4] == pytest.approx(
        math.degrees(math.atan2(-2.0, 10.0)))


def test_an_azimuth_error_across_180_deg_is_wrapped_to_the_short_way():
    # Az = -170 deg against Az_c = +170 deg: 20 deg the short way, not -340.
    e = slot_errors(10.0, math.radians(-170.0), 0.0, 10.0, math.radians(170.0), 0.0)[1]
    assert math.degrees(float(e)) == pytest.approx(20.0)
    assert float(wrap_pi(-math.pi)) == math.pi                 # (-pi, pi], as law.wrap_pi


def test_rows_agree_with_the_laws_plain_functions():
    rng = np.random.default_rng(3)
    vel = rng.normal(0, 15, (500, 3))
    pos_l, pos = rng.normal(0, 50, (500, 3)), rng.normal(0, 50, (500, 3))
    T = velocity_frames(vel)
    dist, az, el, _ = relative_to_leader(pos_l, pos, vel)
    angles = rng.uniform(-20, 20, 500)
    for k in range(500):
        assert T[k] == pytest.approx(np.array(law.velocity_frame(tuple(vel[k]))), abs=1e-12)
        s_vl = law.rotate(law.velocity_frame(tuple(vel[k])), law.sub(tuple(pos_l[k]), tuple(pos[k])))
        assert (dist[k], az[k], el[k]) == pytest.approx(
            (law.norm3(*s_vl), *law.azimuth_elevation(s_vl)), abs=1e-9)
        assert float(wrap_pi(angles[k])) == pytest.approx(law.wrap_pi(angles[k]), abs=1e-12)
