"""swarm.kernels.compiled_law: companion.law compiled by numba returns the plain functions'
floats bit for bit, on hand-made, degenerate and random geometry; and the law's
functions give the paper's numbers worked out by hand.

Only the plain functions are the reference; the compiled ones are the same code, so
any difference would be a compiler's (a fused multiply-add, a different libm call)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion import law as plain
from companion.guidance import PAPER, GuidanceParams, gains_of
from swarm.kernels.compiled_law import law as compiled

DEG = math.pi / 180
NORTH_15 = (15.0, 0.0, 0.0)
NONE = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


def bits(x):
    """Every float of a nested tuple, as its 64 bits."""
    flat = np.array(list(_flat(x)), float)
    return flat.view(np.int64).tolist()


def _flat(x):
    if isinstance(x, tuple):
        for y in x:
            yield from _flat(y)
    else:
        yield float(x)


def both(ref_pos, pos, vel, ref_vel, slot, ff=(0.0, 0.0, 0.0), nbrs=(), params=PAPER):
    """law.command plain and compiled on the same case."""
    g = gains_of(params)
    npos = np.array([p for p, _ in nbrs], float).reshape(-1, 3)
    nvel = np.array([v for _, v in nbrs], float).reshape(-1, 3)
    radii = np.full(len(nbrs), params.d_n_m)
    args = (tuple(map(float, pos)), tuple(map(float, vel)), tuple(map(float, ref_pos)),
            tuple(map(float, ref_vel)), *map(float, slot), tuple(map(float, ff)))
    a = plain.command(*args, npos.tolist(), nvel.tolist(), radii.tolist(), len(nbrs), g)
    b = compiled.command(*args, npos, nvel, radii, len(nbrs), g)
    return a, b


def test_a_follower_three_metres_behind_its_slot_is_pulled_forward_by_f1_times_3():
    # Leader north at 15 m/s; slot 10 m straight behind (Az_c = 0): the follower 13 m
    # behind at the leader's velocity. (1): f1 (13 - 10) = 0.16 * 3 = 0.48 m/s^2 along
    # s_LF (north); (3): no velocity error; (13): Az = El = 0 = the commands.
    a, b = both((0.0, 0.0, -100.0), (-13.0, 0.0, -100.0), NORTH_15, NORTH_15, (10.0, 0.0, 0.0))
    assert a[0] == pytest.approx((0.48, 0.0, 0.0), abs=1e-12)
    assert (a[2], a[3], a[4]) == pytest.approx((13.0, 0.0, 0.0), abs=1e-12)
    assert bits(a) == bits(b)


SLOT = (10.0, 20 * DEG, 5 * DEG)
CASES = {
    "the paper's B2, off its slot, a climbing leader":
        ((0, 100, -100), (-20, 95, -90), (16, 0, 0), (15, 0, -1), SLOT),
    "on the leader (|s| = 0 with d_e > 0: no distance push)":
        ((0, 0, -100), (0, 0, -100), NORTH_15, NORTH_15, SLOT),
    "a leader too slow for its velocity frame":
        ((0, 0, -100), (-10, 0, -100), (14, 1, 0), (0.5, 0, 0), SLOT),
    "a leader straight above (Az faded out)":
        ((0, 0, -100), (0, 0, -90), NORTH_15, NORTH_15, SLOT),
    "a leader at rest":
        ((0, 0, -100), (-10, 3, -100), NORTH_15, (0, 0, 0), SLOT),
    "an azimuth error past 180 deg (wrapped)":
        ((0, 0, -100), (10, -1, -100), NORTH_15, NORTH_15, (10.0, 170 * DEG, 0.0)),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_compiled_equals_plain_on_hand_made_and_degenerate_geometry(case):
    ref_pos, pos, vel, ref_vel, slot = CASES[case]
    a, b = both(ref_pos, pos, vel, ref_vel, slot)
    assert bits(a) == bits(b)
    assert all(math.isfinite(x) for x in _flat(a))


def test_compiled_equals_plain_with_neighbours_coincident_and_a_feedforward():
    # Two neighbours, one coincident (pushed along the relative velocity), the main
    # leader on its virtual leader far off (saturated), a dead band on a1 and a3.
    p = GuidanceParams(a_min_mps2=(0.1, 0.0, 0.1, 0.0))
    nbrs = [((-11, -4, -100), (15, 0.5, 0)), ((-10, -3, -100), (15, -1, 0))]
    a, b = both((0, 0, -100), (-10, -3, -100), NORTH_15, NORTH_15, SLOT, nbrs=nbrs, params=p)
    assert bits(a) == bits(b)
    assert a[1][3] != (0.0, 0.0, 0.0)                    # the push is there
    a, b = both((0, 0, -100), (-50, 30, -80), (10, 5, 2), NORTH_15, (0.0, 0.0, 0.0),
                ff=(0.2, -0.4, 0.0), params=p)
    assert bits(a) == bits(b)
    assert math.hypot(*a[0]) == pytest.approx(p.a_total_max_mps2)


def test_compiled_equals_plain_on_random_states():
    rng = np.random.default_rng(12)
    for params in (PAPER, GuidanceParams(), GuidanceParams(a_min_mps2=(0.1, 0, 0.1, 0.2))):
        for _ in range(400):
            own = rng.normal(0, 3, 3)
            nbrs = [((own + rng.normal(0, 4, 3)).tolist(), rng.normal(15, 3, 3).tolist())
                    for _ in range(rng.integers(0, 4))]
            slot = (float(rng.choice([0.0, 10.0, 25.0])), float(rng.uniform(-4, 4)),
                    float(rng.uniform(-0.5, 0.5)))
            a, b = both(rng.normal(0, 30, 3), own, rng.normal(15, 3, 3), rng.normal(12, 6, 3),
                        slot, ff=rng.normal(0, 0.5, 3), nbrs=nbrs, params=params)
            assert bits(a) == bits(b)


def test_the_decision_rules_compiled_equal_plain():
    rng = np.random.default_rng(5)
    for _ in range(500):
        t, ts = 100.0 + rng.uniform(-1, 1), 100.0 + rng.uniform(-1, 1)
        p, v = tuple(rng.normal(0, 50, 3)), tuple(rng.normal(0, 15, 3))
        q = tuple(rng.normal(0, 5, 3))
        assert plain.live(t, ts, 0.5) == compiled.live(t, ts, 0.5)
        w = rng.choice([0.0, rng.uniform(-0.7, 0.7)])
        assert bits(plain.dead_reckoned(t, ts, p, v, w, 0.5)) == \
            bits(compiled.dead_reckoned(t, ts, p, v, w, 0.5))
        assert plain.near(p, q, 40.0) == compiled.near(p, q, 40.0)
        assert bits(plain.blend(p, v, 0.3)) == bits(compiled.blend(p, v, 0.3))
        a = rng.uniform(-20, 20)
        assert bits(plain.wrap_pi(a)) == bits(compiled.wrap_pi(a))


def test_dead_reckoning_follows_the_reported_turn():
    # 15 m/s north turning right at 0.3 rad/s, 0.5 s late: the arc of radius 50 m swept
    # by 0.15 rad: north 50 sin 0.15 = 7.4719 m, east 50 (1 - cos 0.15) = 0.5614 m, where a
    # straight line says 7.5 m north and 0 east (0.56 m off, w v tau^2 / 2 = 0.5625 m).
    p = plain.dead_reckoned(10.5, 10.0, (0, 0, -100.0), (15, 0, 0), 0.3, 0.5)
    assert p == pytest.approx((7.471907, 0.561446, -100.0), abs=1e-6)
    # Turning left, mirrored; at age 0 the turn changes nothing.
    assert plain.dead_reckoned(10.5, 10.0, (0, 0, 0), (15, 0, 0), -0.3, 0.5)[1] == \
        pytest.approx(-0.561446, abs=1e-6)
    assert plain.dead_reckoned(10.0, 10.0, (1, 2, 3), (15, 0, 0), 0.3, 0.5) == (1.0, 2.0, 3.0)


def test_dead_reckoning_clips_the_age_both_ways():
    # A state 0.2 s old moves on by v * 0.2; one 0.8 s old (or 0.8 s newer) by at most
    # max_age = 0.5 s of its velocity.
    assert plain.dead_reckoned(10.2, 10.0, (0, 0, 0), (15, 0, 0), 0.0, 0.5) == pytest.approx((3, 0, 0))
    assert plain.dead_reckoned(10.8, 10.0, (0, 0, 0), (15, 0, 0), 0.0, 0.5) == pytest.approx((7.5, 0, 0))
    assert plain.dead_reckoned(10.0, 10.8, (0, 0, 0), (15, 0, 0), 0.0, 0.5) == pytest.approx((-7.5, 0, 0))
    assert plain.live(10.5, 10.0, 0.5) and not plain.live(10.5001, 10.0, 0.5)


def test_wrap_pi_is_half_open_at_minus_pi():
    assert plain.wrap_pi(-math.pi) == math.pi
    assert plain.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert plain.wrap_pi(0.25) == 0.25                 # unchanged where no wrap is needed


def test_a_quarter_of_a_coordinated_turn_ends_on_its_circle():
    # 15 m/s north, turning right at 0.24 rad/s: radius R = 15 / 0.24 = 62.5 m about
    # (0, R). A quarter turn later (pi / 2 / 0.24 s) the aircraft is at (R, R) flying
    # east, having climbed at its 1 m/s all the while; a quarter turn earlier it was at
    # (-R, R), flying west.
    w, quarter = 0.24, math.pi / 2 / 0.24
    R = 15.0 / w
    p, v = plain.predicted((0.0, 0.0, -100.0), (15.0, 0.0, -1.0), w, quarter)
    assert p == pytest.approx((R, R, -100.0 - quarter), abs=1e-9)
    assert v == pytest.approx((0.0, 15.0, -1.0), abs=1e-12)
    p, v = plain.predicted((0.0, 0.0, -100.0), (15.0, 0.0, 0.0), w, -quarter)
    assert p == pytest.approx((-R, R, -100.0), abs=1e-9)
    assert v == pytest.approx((0.0, -15.0, 0.0), abs=1e-12)
    # No turn: dead reckoning, bit for bit.
    assert plain.predicted((1.0, 2.0, 3.0), (15.0, 1.0, 0.5), 0.0, 0.2) == \
        ((1.0 + 15.0 * 0.2, 2.0 + 1.0 * 0.2, 3.0 + 0.5 * 0.2), (15.0, 1.0, 0.5))


def test_the_course_rate_of_two_velocities_and_its_compiled_twin():
    # North, then 0.2 s later 2.7 deg to the right: 0.0471 rad / 0.2 s = 0.2356 rad/s;
    # across the +-180 deg cut the short way; none below the speed floor.
    v0, v1 = (15.0, 0.0, 0.0), (15.0 * math.cos(0.0471), 15.0 * math.sin(0.0471), 0.0)
    assert plain.course_rate(v0, v1, 0.2, 1.0) == pytest.approx(0.0471 / 0.2)
    south_w, south_e = (-15.0, -0.1, 0.0), (-15.0, 0.1, 0.0)
    assert plain.course_rate(south_w, south_e, 0.2, 1.0) == pytest.approx(
        -2 * math.atan2(0.1, 15.0) / 0.2)
    assert plain.course_rate((0.5, 0.0, 0.0), v1, 0.2, 1.0) == 0.0
    rng = np.random.default_rng(9)
    for _ in range(300):
        a, b = tuple(rng.normal(0, 15, 3)), tuple(rng.normal(0, 15, 3))
        w, dt = rng.normal(0, 0.3), rng.uniform(-1, 1)
        assert bits(plain.course_rate(a, b, abs(dt), 1.0)) == bits(compiled.course_rate(a, b, abs(dt), 1.0))
        assert bits(plain.predicted(a, b, w, dt)) == bits(compiled.predicted(a, b, w, dt))


def test_a_speed_change_predicted_along_the_velocity_and_its_compiled_twin():
    # Straight north at 15 m/s slowing at 2 m/s^2: 0.5 s later 15 * 0.5 - 2 * 0.5^2 / 2 =
    # 7.25 m on at 14 m/s. At 2 m/s slowing at 10 m/s^2 it stops after 0.2 s, 2^2 / 20 =
    # 0.2 m on, and is still there 1 s later. Speeding up at 1 m/s^2 in a right turn at
    # 0.24 rad/s for a quarter turn (6.545 s): it ends flying east at 15 + 6.545 = 21.545
    # m/s, on the quarter circle scaled by the mean speed 18.27 m/s over 15.
    p, v = plain.predicted_speeding((0.0, 0.0, -100.0), (15.0, 0.0, 0.0), 0.0, -2.0, 0.5)
    assert p == pytest.approx((7.25, 0.0, -100.0)) and v == pytest.approx((14.0, 0.0, 0.0))
    p, v = plain.predicted_speeding((0.0, 0.0, -100.0), (2.0, 0.0, 0.0), 0.0, -10.0, 1.0)
    assert p == pytest.approx((0.2, 0.0, -100.0)) and v == (0.0, 0.0, 0.0)
    w, quarter = 0.24, math.pi / 2 / 0.24
    R = 15.0 / w * (15.0 + 0.5 * quarter) / 15.0
    p, v = plain.predicted_speeding((0.0, 0.0, -100.0), (15.0, 0.0, 0.0), w, 1.0, quarter)
    assert p == pytest.approx((R, R, -100.0)) and v == pytest.approx((0.0, 15.0 + quarter, 0.0))
    rng = np.random.default_rng(11)
    for _ in range(300):
        a, b = tuple(rng.normal(0, 15, 3)), tuple(rng.normal(0, 15, 3))
        w, acc, dt = rng.normal(0, 0.3), rng.normal(0, 5), rng.uniform(-1, 1)
        assert bits(plain.predicted_speeding(a, b, w, 0.0, dt)) == bits(plain.predicted(a, b, w, dt))
        assert bits(plain.predicted_speeding(a, b, w, acc, dt)) == \
            bits(compiled.predicted_speeding(a, b, w, acc, dt))


def test_avoidance_on_the_closest_approach_pushes_a_closing_pair_apart_before_it_is_inside_d_n():
    # We hold still at the origin; a neighbour 10 m ahead and 3 m to the side closes at
    # 5 m/s: |s| = 10.44 m, outside d_N = 5 m, so (19) does nothing. Its closest approach
    # is t* = -(s . dv) / |dv|^2 = 50 / 25 = 2 s away, 3 m to the side: with a 3 s
    # horizon (19) acts on (0, 3, 0), f_s (3 - 5) / 3 (0, 3, 0) = (0, -2, 0) for f_s = 1.
    # With a 1.5 s horizon t* is clipped: (10 - 7.5, 3, 0), |s*| = sqrt(15.25) = 3.905 m,
    # a = (3.905 - 5) / 3.905 (2.5, 3, 0) = (-0.7009, -0.8411, 0). Moving apart (+5 m/s)
    # it is (19) as it is.
    own, still = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    nbr, closing, opening = [(10.0, 3.0, 0.0)], [(-5.0, 0.0, 0.0)], [(5.0, 0.0, 0.0)]
    assert plain.collision_avoidance(own, still, nbr, closing, [5.0], 1, 1.0, 0.0) == (0.0, 0.0, 0.0)
    assert plain.collision_avoidance(own, still, nbr, closing, [5.0], 1, 1.0, 3.0) == \
        pytest.approx((0.0, -2.0, 0.0))
    assert plain.collision_avoidance(own, still, nbr, closing, [5.0], 1, 1.0, 1.5) == \
        pytest.approx((-0.70092, -0.84111, 0.0), abs=1e-5)
    assert plain.collision_avoidance(own, still, nbr, opening, [5.0], 1, 1.0, 3.0) == (0.0, 0.0, 0.0)
    assert not plain.near_ahead(nbr[0], closing[0], own, still, 5.0, 0.0)
    assert plain.near_ahead(nbr[0], closing[0], own, still, 5.0, 1.5)
    assert not plain.near_ahead(nbr[0], opening[0], own, still, 5.0, 3.0)
    rng = np.random.default_rng(13)
    for _ in range(300):
        p, v = tuple(rng.normal(0, 5, 3)), tuple(rng.normal(0, 5, 3))
        q, u = rng.normal(0, 5, (2, 3)), rng.normal(0, 5, (2, 3))
        h = float(rng.uniform(0, 3))
        args = (p, v, q, u, np.array([5.0, 4.0]), 2, 1.0, h)
        assert bits(plain.collision_avoidance(p, v, q.tolist(), u.tolist(), [5.0, 4.0], 2, 1.0, h)) \
            == bits(compiled.collision_avoidance(*args))
        assert plain.near_ahead(tuple(q[0]), tuple(u[0]), p, v, 5.0, h) == \
            compiled.near_ahead(tuple(q[0]), tuple(u[0]), p, v, 5.0, h)
