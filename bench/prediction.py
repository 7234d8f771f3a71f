"""The prediction's own error: a state tau old brought to now, against the truth at now.

    python -m bench.prediction [--scenarios v9_turn,...] [--latencies 50,150,300,500]

Each scenario is flown in lockstep with its own file (no bus faults: an instant bus), and
every vehicle's true position and velocity (the plant's, float64, every tick) is kept.
Each tick's true state is then taken as a state sent at that tick, carrying the turn
rate its sender would put on the wire (companion.path_slot.TurnRate fed the true
velocities at the tick rate, as a companion feeds it its fixes), and brought tau later
by the product's own ``companion.law.dead_reckoned``: as a coordinated turn at that
rate, and at turn rate 0, the straight line (position + velocity x tau) it replaced.
The error is the distance to the true position tau later (cubic Hermite through the
ticks' positions and velocities where tau is not a whole number of ticks: through every
other tick alone, 40 ms apart, it puts the ones left out within 1.4 um in v9_turn). So
the figures are the motion model's alone: no navigation error, no quantisation of the
messages, no lost states.

Each state is put in one of three kinds of flight by the true course rate (the
course's change over +-0.1 s) over the span the prediction rests on, from the oldest
velocity its turn rate is taken from (TURN_RATE_WINDOW_S before it) to now:
``straight`` (below STRAIGHT_BELOW_RPS throughout), ``steady turn`` (turning, the rate
within STEADY_WITHIN_RPS throughout) and ``changing`` (rolling in, out, or reversing).
A coordinated-turn prediction is exact in the first two; in the third it misses what
the rate did meanwhile (tests/test_prediction_bench.py works those errors out by hand).
Printed per scenario and latency: the median, 95th percentile and largest error over
all its vehicles' states, per kind of flight, for both models, and which state made the
coordinated turn's largest.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from companion import law
from companion.path_slot import MIN_SPEED_MPS, TURN_RATE_WINDOW_S, TurnRate

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("v9_turn", "v9_s_turn", "paper_v5_orbit", "paper_v5_mission", "v9_mission_px4")
LATENCIES_MS = (50.0, 150.0, 300.0, 500.0)
# Kinds of flight. 0.02 rad/s is a twelfth of the 20 deg bank's 0.24 rad/s at 15 m/s;
# over 0.5 s at 15 m/s a rate that far off moves a coordinated turn's end by 4 cm.
STRAIGHT_BELOW_RPS = 0.02
STEADY_WITHIN_RPS = 0.02
RATE_HALF_SPAN_S = 0.1      # the true course rate: the change over +-this
KINDS = ("straight", "steady turn", "changing")


@dataclass
class Errors:
    """Per state sent (every sample whose now is still inside the series): its time, the
    position errors of both models tau later (m) and its kind of flight (index in KINDS)."""
    t_s: np.ndarray
    turn_m: np.ndarray
    straight_m: np.ndarray
    kind: np.ndarray


def wire_turn_rates(t_s: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """The turn rate a state sent at each sample carries: the sender's TurnRate fed every
    sample up to it."""
    rate = TurnRate()
    out = np.empty(len(t_s))
    for k in range(len(t_s)):
        rate.add(float(t_s[k]), tuple(vel[k]))
        out[k] = rate.rate()
    return out


def true_course_rates(t_s: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """The course's rate at each sample, over +-RATE_HALF_SPAN_S (clipped at the ends)."""
    n = len(t_s)
    dt = (t_s[-1] - t_s[0]) / (n - 1)
    m = max(1, int(round(RATE_HALF_SPAN_S / dt)))
    out = np.empty(n)
    for k in range(n):
        a, b = max(k - m, 0), min(k + m, n - 1)
        out[k] = law.course_rate(tuple(vel[a]), tuple(vel[b]), float(t_s[b] - t_s[a]),
                                 MIN_SPEED_MPS)
    return out


def errors(t_s, pos, vel, tau_s: float, max_age_s: float) -> Errors:
    """The position error of a state sent at each sample (t_s, pos, vel: one vehicle's
    true series, (n,), (n, 3), (n, 3), evenly spaced) brought tau_s on by
    law.dead_reckoned, as a coordinated turn at the rate its state carries and as a
    straight line, against the true position tau_s later."""
    t_s, pos, vel = (np.asarray(x, float) for x in (t_s, pos, vel))
    if not 0.0 < tau_s <= max_age_s:
        raise ValueError(f"tau_s = {tau_s}: expected 0 < tau_s <= max_age_s = {max_age_s} "
                         "(an older state is not live: not predicted at all)")
    truth = CubicHermiteSpline(t_s, pos, vel, axis=0)
    sent = np.flatnonzero(t_s + tau_s <= t_s[-1])
    now = t_s[sent] + tau_s
    true_now = truth(now)
    turn_rates = wire_turn_rates(t_s, vel)
    turn = np.empty(len(sent))
    straight = np.empty(len(sent))
    for i, k in enumerate(sent):
        p, v, then = tuple(pos[k]), tuple(vel[k]), float(t_s[k])
        a = law.dead_reckoned(float(now[i]), then, p, v, float(turn_rates[k]), max_age_s)
        b = law.dead_reckoned(float(now[i]), then, p, v, 0.0, max_age_s)
        turn[i] = math.dist(a, true_now[i])
        straight[i] = math.dist(b, true_now[i])
    w = true_course_rates(t_s, vel)
    kind = np.empty(len(sent), np.int8)
    for i, k in enumerate(sent):
        lo = np.searchsorted(t_s, t_s[k] - TURN_RATE_WINDOW_S - 1e-9)
        hi = np.searchsorted(t_s, now[i] + 1e-9, side="right")
        span = w[lo:hi]
        if np.max(np.abs(span)) < STRAIGHT_BELOW_RPS:
            kind[i] = 0
        elif np.max(span) - np.min(span) < STEADY_WITHIN_RPS:
            kind[i] = 1
        else:
            kind[i] = 2
    return Errors(t_s[sent], turn, straight, kind)


def flown_truth(name: str):
    """(scenario, t_s (n,), pos (n, N, 3), vel (n, N, 3)): the scenario flown in lockstep
    with its own file, the plant's true state at every tick."""
    from swarm.run.lockstep import run_lockstep
    from swarm.scenario.file import load
    sc = load(REPO / "configs" / f"{name}.toml")
    t, pos, vel = [], [], []

    def keep(time_s, fleet, _modes):
        t.append(time_s)
        pos.append(fleet.pos_ned_m.copy())
        vel.append(fleet.vel_ned_mps.copy())
    run_lockstep(sc, None, observe=keep)
    return sc, np.array(t), np.array(pos), np.array(vel)


def _stats(x: np.ndarray) -> str:
    if len(x) == 0:
        return f"{'-':>7} {'-':>7} {'-':>7}"
    return f"{np.median(x):7.3f} {np.percentile(x, 95):7.3f} {np.max(x):7.3f}"


def report(name: str, latencies_ms) -> None:
    sc, t, pos, vel = flown_truth(name)
    max_age = sc.companion.settings.max_state_age_s
    print(f"\n{name}: {pos.shape[1]} vehicles, {t[-1]:.0f} s at {sc.rate_hz:g} Hz, "
          f"max_state_age_s {max_age:g}")
    print(f"  {'tau':>7}  {'flight':11} {'states':>7}   {'coordinated turn, m':>23}"
          f"   {'straight line, m':>23}")
    print(f"  {'':7}  {'':11} {'':7}   {'median     p95     max':>23}   {'median     p95     max':>23}")
    for lat in latencies_ms:
        tau = lat / 1000.0
        if tau > max_age:
            print(f"  {lat:4.0f} ms  older than max_state_age_s: not live, not predicted")
            continue
        per = [errors(t, pos[:, j], vel[:, j], tau, max_age) for j in range(pos.shape[1])]
        turn = np.concatenate([e.turn_m for e in per])
        straight = np.concatenate([e.straight_m for e in per])
        kind = np.concatenate([e.kind for e in per])
        when = np.concatenate([e.t_s for e in per])
        who = np.concatenate([np.full(len(e.t_s), s) for e, s in zip(per, sc.sysids)])
        for k, label in [(-1, "all")] + list(enumerate(KINDS)):
            sel = np.ones(len(kind), bool) if k < 0 else kind == k
            worst = ""
            if np.any(sel):
                i = np.flatnonzero(sel)[np.argmax(turn[sel])]
                worst = f"   largest: sysid {who[i]}, sent at {when[i]:.1f} s"
            print(f"  {lat:4.0f} ms  {label:11} {np.count_nonzero(sel):7d}   "
                  f"{_stats(turn[sel])}   {_stats(straight[sel])}{worst}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--latencies", default=",".join(f"{x:g}" for x in LATENCIES_MS),
                    help="state ages tau, ms")
    a = ap.parse_args(argv)
    lats = [float(x) for x in a.latencies.split(",")]
    print("lockstep, an instant bus; the error of a true state tau old brought to now by "
          "companion.law.dead_reckoned, against the truth at now (position, m)")
    for name in a.scenarios.split(","):
        report(name, lats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
