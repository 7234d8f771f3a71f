"""sitl.nav_errors against statistics worked out by hand (docs/sitl.md, "Navigation
errors"): the Gauss-Markov bias's variance and correlation time, the common fraction's
correlation, the raw fixes' rate and lag, the EKF output's filtered noise, the
innovation checks; seeded, milliseconds each."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.nav_errors import (
    CLASSES,
    EKF_TAU_S,
    GLITCH_RADIUS_M,
    RESET_TIMEOUT_S,
    NavErrors,
    gm_step,
    gnss_class,
)


def test_gauss_markov_variance_and_correlation_time():
    # 4000 independent processes, sigma 2 m, tau 60 s, stepped at 1 s for 600 s.
    rng = np.random.default_rng(1)
    n, sigma, tau = 4000, 2.0, 60.0
    x = sigma * rng.standard_normal(n)
    x0 = x.copy()
    for _ in range(int(tau)):
        x = gm_step(x, sigma, tau, 1.0, rng.standard_normal(n))
    # Stationary: variance sigma^2 at any time; correlation after tau is e^-1.
    assert np.var(x) == pytest.approx(sigma ** 2, rel=0.06)
    assert np.corrcoef(x0, x)[0, 1] == pytest.approx(math.exp(-1.0), abs=0.03)


def test_step_size_does_not_change_the_statistics():
    # Exact discretisation: 60 steps of 1 s or one of 60 s give the same correlation.
    rng = np.random.default_rng(2)
    x0 = rng.standard_normal(4000)
    one = gm_step(x0, 1.0, 60.0, 60.0, rng.standard_normal(4000))
    assert np.corrcoef(x0, one)[0, 1] == pytest.approx(math.exp(-1.0), abs=0.03)
    assert np.var(one) == pytest.approx(1.0, rel=0.06)


def test_common_fraction_is_the_correlation_between_two_vehicles():
    # Two vehicles, rho 0.8, sampled every 2 tau over many tau: corr = 0.8, and the
    # relative bias has sigma sqrt(2 (1 - rho)) sigma.
    std = CLASSES["standard"]
    a, b = [], []
    for seed in range(300):
        nav = NavErrors([std, std], seed, common_fraction=0.8)
        bias = nav.bias()
        a.append(bias[0, :2])
        b.append(bias[1, :2])
    a, b = np.concatenate(a), np.concatenate(b)
    assert np.corrcoef(a, b)[0, 1] == pytest.approx(0.8, abs=0.04)
    assert np.std(a - b) == pytest.approx(std.bias_h_m * math.sqrt(0.4), rel=0.08)
    assert std.relative_sigma_m == pytest.approx(2.1 * math.sqrt(0.4))


def test_raw_fixes_come_at_the_rate_and_arrive_after_the_lag():
    std = CLASSES["standard"]            # 5 Hz, 0.11 s
    nav = NavErrors([std], 3)
    seen = []
    for k in range(101):                 # 2 s at 50 Hz
        t = k * 0.02
        nav.step(t, np.array([[15.0 * t, 0.0, -100.0]]), np.array([[15.0, 0.0, 0.0]]))
        raw = nav.raw[0]
        if raw is not None and (not seen or seen[-1][1] != raw.time_s):
            seen.append((t, raw.time_s))
    epochs = [e for _, e in seen]
    assert epochs[:5] == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8])
    # A fix made at an epoch arrives at the first tick at or after epoch + 0.11 s.
    for arrived, epoch in seen:
        assert arrived - epoch == pytest.approx(0.12, abs=1e-9)


def test_ekf_output_is_current_and_filters_the_white_noise():
    # No bias (sigma 0), white noise 1 m a fix at 5 Hz: at the fix instants the output's
    # error obeys e' = phi e + (1 - phi) n, phi = exp(-0.2 / tau_ekf), whose variance is
    # (1 - phi) / (1 + phi) sigma_n^2. The output is about the plant's position NOW.
    from dataclasses import replace
    cls = replace(CLASSES["standard"], bias_h_m=0.0, bias_v_m=0.0, noise_h_m=1.0, lag_s=0.0)
    n = 200
    nav = NavErrors([cls] * n, 4)
    errs = []
    for k in range(0, 3001):             # 60 s at 50 Hz
        t = k * 0.02
        truth = np.column_stack([np.full(n, 15.0 * t), np.zeros(n), np.full(n, -100.0)])
        nav.step(t, truth, np.tile([15.0, 0.0, 0.0], (n, 1)))
        if k > 500 and k % 10 == 9:      # just before the next fix
            errs.append((nav.est_pos - truth)[:, 0].copy())
    phi = math.exp(-0.2 / EKF_TAU_S)
    assert np.var(np.concatenate(errs)) == pytest.approx((1 - phi) / (1 + phi), rel=0.08)


def _run(nav, t0, t1, glitch_at=None, clear_at=None, glitch=(30.0, 0.0, 0.0)):
    out = []
    for k in range(int(round(t0 / 0.02)), int(round(t1 / 0.02)) + 1):
        t = k * 0.02
        if glitch_at is not None and abs(t - glitch_at) < 1e-9:
            nav.set_glitch(0, glitch)
        if clear_at is not None and abs(t - clear_at) < 1e-9:
            nav.set_glitch(0, (0.0, 0.0, 0.0))
        truth = np.array([[15.0 * t, 0.0, -100.0]])
        nav.step(t, truth, np.array([[15.0, 0.0, 0.0]]))
        out.append((t, float(nav.est_pos[0, 0] - truth[0, 0])))
    return out


def test_a_glitch_beyond_the_glitch_radius_resets_the_ekf_both_ways():
    nav = NavErrors([CLASSES["ideal"]], 5)
    out = dict(_run(nav, 0.0, 6.0, glitch_at=2.0, clear_at=3.0))
    assert out[1.98] == 0.0
    # The glitched fix made at 2.0 s arrives at once (ideal: no lag) and is > 25 m off.
    assert out[2.0] == pytest.approx(30.0)
    assert out[3.0] == 0.0 and out[6.0] == 0.0     # reset back, bit for bit the plant's
    assert nav.counters["resets"] == 2 and GLITCH_RADIUS_M == 25.0


def test_a_glitch_inside_the_radius_is_rejected_then_taken_after_the_timeout():
    nav = NavErrors([CLASSES["ideal"]], 6)
    out = dict(_run(nav, 0.0, 14.0, glitch_at=1.0, glitch=(10.0, 0.0, 0.0)))
    assert out[1.0 + RESET_TIMEOUT_S - 0.02] == 0.0       # coasting on the last good fix
    assert out[1.0 + RESET_TIMEOUT_S] == pytest.approx(10.0)
    assert nav.counters["rejected"] > 0 and nav.counters["resets"] == 1


def test_ideal_is_the_plant_bit_for_bit():
    nav = NavErrors([CLASSES["ideal"]] * 3, 7)
    pos = np.array([[0.1, 0.2, -100.3], [1e3 / 3, -7.0, -50.0], [5.5, 6.6, -7.7]])
    vel = np.array([[15.0, 0.1, -0.2], [14.0, 1.0 / 3, 0.0], [0.0, 0.0, 0.0]])
    for k in range(20):
        nav.step(k * 0.02, pos, vel)
        assert np.array_equal(nav.est_pos, pos) and np.array_equal(nav.est_vel, vel)


def test_unknown_class_names_the_choices():
    with pytest.raises(ValueError, match="ideal, rtk, standard"):
        gnss_class("cheap")
