"""bench.prediction's core (``errors``) on arcs made by hand, against the errors worked
out by hand for each motion model.

Level flight at V = 15 m/s, course psi(t) from north, sampled at 16 Hz (1/16 s is exact
in binary, so the sender's turn rate window is exactly what path_slot.TurnRate's
contract says: the change from the newest sample at least TURN_RATE_WINDOW_S = 0.2 s
older, here 4 samples = W = 0.25 s back).

- Straight: both models exact.
- A steady turn at w (coordinated, constant speed): the coordinated-turn model is exact
  (0); the straight line misses the arc's bend, whose end is (V/w)(sin wt, 1 - cos wt)
  from its start against V t straight on: |error| = (V/w) sqrt((wt - sin wt)^2 +
  (1 - cos wt)^2), about a t^2 / 2 with a = V w the centripetal acceleration.
- A turn entered at once (a step of the rate from 0 to w): the worst state is the one
  sent as the turn begins, which still says straight: the straight line's a tau^2 / 2.
- A roll-rate-limited entry, the rate ramping at w' = w / T_r: a state sent at s into
  the ramp (with its whole window in the ramp) carries the course change over the last
  W, w' (s - W/2), while the course gains w' s u + w' u^2 / 2 in the u after it; the
  difference, w' W u / 2 + w' u^2 / 2, integrated over tau at V (small angles) leaves
  V w' (W tau^2 / 4 + tau^3 / 6) sideways; sent just as the ramp begins (rate 0 on the
  wire), V w' tau^3 / 6. Both are below the step's a tau^2 / 2 (a = V w).
  The small-angle step is good to 0.1 % here (the two courses part by 0.023 rad at most in 0.5 s).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import fresnel

from bench.prediction import KINDS, errors

V = 15.0
W_RPS = 0.24             # a 20 deg bank at 15 m/s: g tan 20 deg / 15 = 0.238 rad/s
DT = 1.0 / 16.0
WINDOW_S = 0.25          # 4 samples: the newest at least 0.2 s older
TAUS = (0.05, 0.15, 0.3, 0.5)
MAX_AGE_S = 0.5


def _times(t0: float, t1: float) -> np.ndarray:
    return np.arange(int(round(t0 / DT)), int(round(t1 / DT)) + 1) * DT


def arc(t: np.ndarray, w_rps: float, ramp_s: float):
    """Straight north before t = 0, the rate ramping from 0 to w_rps over ramp_s (0: at
    once), steady after: positions and velocities in closed form (Fresnel integrals over
    the ramp: the course is w' t^2 / 2 there)."""
    pos = np.zeros((len(t), 3))
    psi = np.zeros(len(t))
    pos[:, 2] = -100.0
    wd = w_rps / ramp_s if ramp_s > 0 else 0.0
    if ramp_s > 0:
        k = math.sqrt(math.pi / wd)
        s_r, c_r = fresnel(ramp_s / k)
        p_r, psi_r = V * k * np.array([c_r, s_r]), 0.5 * wd * ramp_s ** 2
    else:
        p_r, psi_r = np.zeros(2), 0.0
    for i, ti in enumerate(t):
        if ti < 0:
            pos[i, :2] = V * ti, 0.0
        elif ramp_s > 0 and ti <= ramp_s:
            s, c = fresnel(ti / k)
            pos[i, :2] = V * k * c, V * k * s
            psi[i] = 0.5 * wd * ti ** 2
        else:
            psi[i] = psi_r + w_rps * (ti - ramp_s)
            pos[i, :2] = p_r + (V / w_rps) * np.array([math.sin(psi[i]) - math.sin(psi_r),
                                                       math.cos(psi_r) - math.cos(psi[i])])
    vel = np.column_stack([V * np.cos(psi), V * np.sin(psi), np.zeros(len(t))])
    return pos, vel


def chord_miss(w_rps: float, tau: float) -> float:
    """The straight line's miss of a steady turn after tau."""
    th = w_rps * tau
    return (V / w_rps) * math.hypot(th - math.sin(th), 1.0 - math.cos(th))


def at(e, t_s: float) -> int:
    return int(np.flatnonzero(np.isclose(e.t_s, t_s))[0])


@pytest.mark.parametrize("tau", TAUS)
def test_straight_flight_is_exact_for_both(tau):
    t = _times(0.0, 10.0)
    pos = np.column_stack([V * t, np.zeros(len(t)), np.full(len(t), -100.0)])
    vel = np.tile([V, 0.0, 0.0], (len(t), 1))
    e = errors(t, pos, vel, tau, MAX_AGE_S)
    assert len(e.t_s) == len(t) - math.ceil(tau / DT - 1e-9)
    assert np.max(e.turn_m) < 1e-9 and np.max(e.straight_m) < 1e-9
    assert set(e.kind.tolist()) == {KINDS.index("straight")}


@pytest.mark.parametrize("tau", TAUS)
def test_a_steady_turn_is_exact_as_a_coordinated_turn_and_bends_off_a_straight_line(tau):
    t = _times(0.0, 20.0)
    pos, vel = arc(t, W_RPS, 0.0)
    e = errors(t, pos, vel, tau, MAX_AGE_S)
    full = e.t_s >= DT              # the first state has no rate yet (one sample)
    assert np.max(e.turn_m[full]) < 1e-6
    assert np.allclose(e.straight_m[full], chord_miss(W_RPS, tau), rtol=1e-6, atol=0)
    # ... which is a tau^2 / 2 to within its third-order term: 0.45 m at 0.5 s
    assert chord_miss(W_RPS, tau) == pytest.approx(V * W_RPS * tau ** 2 / 2, rel=W_RPS * tau)
    assert set(e.kind[full].tolist()) == {KINDS.index("steady turn")}


@pytest.mark.parametrize("tau", TAUS)
def test_a_turn_entered_at_once_costs_both_models_a_tau2_over_2_at_its_start(tau):
    t = _times(-5.0, 10.0)
    pos, vel = arc(t, W_RPS, 0.0)
    e = errors(t, pos, vel, tau, MAX_AGE_S)
    k = at(e, 0.0)
    assert e.turn_m[k] == pytest.approx(chord_miss(W_RPS, tau), rel=1e-6)
    assert e.straight_m[k] == pytest.approx(chord_miss(W_RPS, tau), rel=1e-6)
    assert int(np.argmax(e.turn_m)) == k            # the state that still says straight
    assert np.max(e.turn_m[e.t_s + tau <= 0.0]) < 1e-9
    assert np.max(e.turn_m[e.t_s >= WINDOW_S]) < 1e-6     # its window all in the turn
    assert e.kind[k] == KINDS.index("changing")


@pytest.mark.parametrize("tau", TAUS)
def test_a_roll_rate_limited_entry_costs_the_ramp_the_rate_on_the_wire_lags(tau):
    ramp_s = 2.0
    wd = W_RPS / ramp_s
    t = _times(-5.0, 10.0)
    pos, vel = arc(t, W_RPS, ramp_s)
    e = errors(t, pos, vel, tau, MAX_AGE_S)
    onset = at(e, 0.0)
    assert e.turn_m[onset] == pytest.approx(V * wd * tau ** 3 / 6, rel=1e-3)
    in_ramp = np.flatnonzero((e.t_s >= WINDOW_S) & (e.t_s + tau <= ramp_s))
    assert len(in_ramp) >= 8
    assert np.allclose(e.turn_m[in_ramp], V * wd * (WINDOW_S * tau ** 2 / 4 + tau ** 3 / 6),
                       rtol=1e-3, atol=0)
    # The straight line misses the course the state already had as well: V w' s tau^2 / 2 more.
    s = e.t_s[in_ramp]
    assert np.allclose(e.straight_m[in_ramp], V * wd * (s * tau ** 2 / 2 + tau ** 3 / 6),
                       rtol=1e-3, atol=0)
    assert np.max(e.turn_m) < V * W_RPS * tau ** 2 / 2          # below the step's
    assert np.max(e.turn_m[e.t_s >= ramp_s + WINDOW_S]) < 1e-6   # steady again: exact
    assert set(e.kind[in_ramp].tolist()) == {KINDS.index("changing")}


def test_a_state_older_than_max_state_age_is_refused():
    t = _times(0.0, 2.0)
    pos, vel = arc(t, W_RPS, 0.0)
    with pytest.raises(ValueError, match="max_age_s"):
        errors(t, pos, vel, 0.6, MAX_AGE_S)
