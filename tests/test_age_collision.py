"""Collision avoidance on late states (companion.law.collision_radius): (19)'s radius about
a neighbour grows by what its state's age can hide, a_max tau^2 / 2 + |v| eps, and an
instant state keeps the paper's d_N bit for bit; numbers worked out by hand."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion import law as plain
from companion.controller import GUIDANCE_FORMATION, FormationController
from companion.graph import load_graph
from companion.guidance import PAPER, GuidanceParams
from companion.trajectory import StraightLevel
from messages.bus import VehicleState
from messages.config import ConfigError, Section
from swarm.kernels.compiled_law import law as compiled

SOUTH = (-15.0, 0.0, 0.0)


def test_the_radius_grows_by_half_a_max_tau_squared_and_speed_times_the_clock_error():
    # d_N 5 m, a state 0.4 s old, a_max 6 m/s^2: 6 * 0.4^2 / 2 = 0.48 m. With a 2 ms
    # clock error on a neighbour at |(12, 9, 0)| = 15 m/s: 15 * 0.002 = 0.03 m more.
    v = (12.0, 9.0, 0.0)
    assert plain.collision_radius(5.0, 0.4, v, 6.0, 0.0) == pytest.approx(5.48, abs=1e-12)
    assert plain.collision_radius(5.0, 0.4, v, 6.0, 0.002) == pytest.approx(5.51, abs=1e-12)
    # A state 0.4 s newer than our fix is carried back as far: the same margin.
    assert plain.collision_radius(5.0, -0.4, v, 6.0, 0.0) == pytest.approx(5.48, abs=1e-12)
    # At max_state_age_s = 0.5 s: 6 * 0.25 / 2 = 0.75 m, the most the default adds.
    assert plain.collision_radius(5.0, 0.5, v, 6.0, 0.0) == pytest.approx(5.75, abs=1e-12)
    # The age is clipped as dead reckoning clips it: 0.8 s old counts as 0.5 s.
    assert plain.state_age(10.8, 10.0, 0.5) == 0.5 and plain.state_age(10.0, 10.8, 0.5) == -0.5


def test_an_instant_state_keeps_the_papers_radius_bit_for_bit_and_compiled_agrees():
    rng = np.random.default_rng(4)
    for _ in range(300):
        d_n = float(rng.uniform(0.5, 20.0))
        v = tuple(rng.normal(0, 15, 3))
        assert plain.collision_radius(d_n, 0.0, v, 6.0, 0.0) == d_n        # exactly
        age, a, eps = float(rng.uniform(-0.5, 0.5)), float(rng.uniform(0, 10)), \
            float(rng.choice([0.0, 0.003]))
        r = plain.collision_radius(d_n, age, v, a, eps)
        assert r == compiled.collision_radius(d_n, age, v, a, eps)
        assert plain.state_age(100.0, 100.0 - age, 0.5) == compiled.state_age(100.0, 100.0 - age, 0.5)


# B1 the main leader flying north from the origin; B2 comes the other way, head-on,
# offset to the east.
DOC = {"formation": {"d_e_m": 10.0}, "vehicles": [
    {"sysid": 1, "name": "B1"}, {"sysid": 2, "name": "B2", "leader": 1, "az_cmd_deg": 20.0}]}
T0 = 1.8e9


def _b1(params):
    c = FormationController(1, load_graph(DOC), params, StraightLevel((0.0, 0.0, -100.0)), 0.5)
    c.start_utc_s = T0
    return c


def _push(params, age_s, east_m=5.3, sigma_m=0.0, own_sigma_m=0.0):
    """(19)'s push on B1 at the origin from B2, whose state, age_s old, dead-reckons to
    east_m east of B1 flying south."""
    c = _b1(params)
    pos = (15.0 * age_s, east_m, -100.0)          # where B2 was, 15 m/s * age north
    c.on_state(VehicleState(2, 1, T0 - age_s, pos, SOUTH, 47.4, 8.5, 100.0, True, sigma_m))
    d = c.update(T0, np.array([0.0, 0.0, -100.0]), np.array([15.0, 0.0, 0.0]), own_sigma_m)
    assert d.mode == GUIDANCE_FORMATION
    return d.guidance.behaviours_mps2[3]


def test_a_late_head_on_neighbour_inside_what_its_age_hides_is_pushed_off():
    # B2's state is 0.375 s old (exact in binary, at T0 too) and dead-reckons to 5.3 m
    # east of B1, outside d_N = 5 m. Had B2 turned towards B1 at 6 m/s^2 since, unseen,
    # it is 6 * 0.375^2 / 2 = 0.421875 m further west, 4.878 m from B1: inside d_N,
    # and the paper's radius pushes nothing.
    age = 0.375
    assert _push(replace(PAPER, collision_accel_max_mps2=0.0), age).tolist() == [0, 0, 0]
    # The grown radius 5.421875 m does: (19) fs (5.3 - 5.421875) / 5.3 * (0, 5.3, 0)
    # = (0, -0.121875, 0), west, away from B2 (under a4's 5 m/s^2 cap).
    assert _push(PAPER, age).tolist() == pytest.approx([0.0, -0.121875, 0.0], abs=1e-12)
    # The same geometry from an instant state: the paper's d_N, nothing.
    assert _push(PAPER, 0.0).tolist() == [0.0, 0.0, 0.0]
    # Inside d_N the push is (19)'s on the grown radius: at 4.8 m,
    # (4.8 - 5.421875) / 4.8 * 4.8 = -0.621875 against -0.2 with the paper's radius.
    assert _push(PAPER, age, 4.8)[1] == pytest.approx(-0.621875, abs=1e-12)
    assert _push(replace(PAPER, collision_accel_max_mps2=0.0), age, 4.8)[1] == \
        pytest.approx(-0.2, abs=1e-12)


def test_the_reported_position_errors_and_the_age_add_up():
    # d_n_sigmas 2, B2 reports 0.3 m, B1 0.4 m: 2 * hypot(0.3, 0.4) = 1 m, and the
    # 0.375 s age 0.421875 m more: r = 6.421875 m. B2 predicted 6.3 m east: (19) gives
    # (6.3 - 6.421875) / 6.3 * 6.3 = -0.121875 east; without the age, nothing.
    p = replace(PAPER, d_n_sigmas=2.0)
    got = _push(p, 0.375, 6.3, sigma_m=0.3, own_sigma_m=0.4)
    assert got.tolist() == pytest.approx([0.0, -0.121875, 0.0], abs=1e-12)
    assert _push(p, 0.0, 6.3, sigma_m=0.3, own_sigma_m=0.4).tolist() == [0.0, 0.0, 0.0]


def test_past_max_state_age_a_neighbour_is_not_live_and_pushes_nothing():
    # 0.6 s old (max_state_age_s 0.5): not live, so not a neighbour (the hold rules' own
    # test of freshness), whatever it dead-reckons to.
    assert _push(PAPER, 0.6, 2.0).tolist() == [0.0, 0.0, 0.0]


def test_the_margin_is_read_from_the_guidance_table_with_its_bounds():
    sec = Section({"collision_accel_max_mps2": 3.0, "collision_clock_error_s": 0.001}, "guidance")
    p = GuidanceParams.from_section(sec)
    assert (p.collision_accel_max_mps2, p.collision_clock_error_s) == (3.0, 0.001)
    d = GuidanceParams.from_section(Section({}, "guidance"))
    assert (d.collision_accel_max_mps2, d.collision_clock_error_s) == (6.0, 0.0)
    with pytest.raises(ConfigError, match=r"guidance.collision_accel_max_mps2 = -1.0: expected"):
        GuidanceParams.from_section(Section({"collision_accel_max_mps2": -1.0}, "guidance"))
    with pytest.raises(ConfigError, match=r"collision_clock_error_s = 2.0: expected a number <= 0.5"):
        GuidanceParams.from_section(Section({"collision_clock_error_s": 2.0}, "guidance"))
    assert math.isfinite(p.collision_accel_max_mps2)
