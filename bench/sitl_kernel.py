"""Benchmark: real-time factor of the 6-DOF + BTT core, beside JSBSim's c172p.

    python -m bench.sitl_kernel [--seconds 20] [--no-jsbsim]

Prints, for N = 1, 5, 50, 100 vehicles at the 200 Hz physics rate with the autopilot in
the loop, the wall time per vehicle-step and the real-time factor, stepping one physics
step per call (as the MAVLink host does) and four (one 50 Hz guidance tick, as the
lockstep runner does); then JSBSim's c172p per-step cost at the same dt in the same run
(pip install jsbsim, the optional `bench` extra). Single-threaded: numba kernels are not
parallel, so this is one core.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from sitl.airframe import load_airframe
from sitl.autopilot import load_autopilot
from sitl.fleet import PHYSICS_DT_S, Commands, Fleet, InitialCondition
from sitl.modes import Mode

REPO = Path(__file__).resolve().parents[1]


def _fleet(n: int) -> tuple[Fleet, Commands]:
    af = load_airframe(REPO / "configs/airframes/paper_mav.toml")
    ap = load_autopilot(REPO / "configs/autopilot.toml")
    fleet = Fleet(af, ap, [InitialCondition(np.array([0.0, 30.0 * i, -100.0])) for i in range(n)])
    cmd = Commands.for_fleet(fleet)
    cmd.mode[:] = Mode.OFFBOARD
    cmd.accel_ned_mps2[:] = [0.0, 1.0, -0.2]  # a gentle climbing turn: every channel works
    return fleet, cmd


def time_fleet(n: int, sim_seconds: float, steps_per_call: int, repeats: int = 3) -> float:
    """Median wall seconds per physics step of the whole fleet."""
    fleet, cmd = _fleet(n)
    dt = PHYSICS_DT_S * steps_per_call
    fleet.step(cmd, dt)  # compile / load the cached kernel outside the timing
    calls = max(1, int(sim_seconds / dt))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fleet.step(cmd, dt)
        samples.append((time.perf_counter() - t0) / (calls * steps_per_call))
    return statistics.median(samples)


def time_jsbsim(dt: float, sim_seconds: float, repeats: int = 3) -> float | None:
    try:
        import jsbsim
    except ImportError:
        return None
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.load_model("c172p")
    fdm.set_dt(dt)
    fdm["ic/h-sl-ft"] = 3000.0
    fdm["ic/vc-kts"] = 100.0
    fdm["propulsion/set-running"] = -1
    fdm.run_ic()
    fdm["fcs/throttle-cmd-norm"] = 0.7
    steps = int(sim_seconds / dt)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            fdm.run()
        samples.append((time.perf_counter() - t0) / steps)
    return statistics.median(samples)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per sample")
    ap.add_argument("--no-jsbsim", action="store_true")
    args = ap.parse_args(argv)
    print(f"physics {1 / PHYSICS_DT_S:.0f} Hz, {args.seconds:.0f} s simulated per sample, "
          "median of 3, one core")
    print(f"{'N':>4} {'steps/call':>10} {'us/step':>10} {'us/vehicle-step':>16} {'x real time':>12}")
    per_vehicle_1 = {}
    for n in (1, 5, 50, 100):
        for spc in (1, 4):
            t = time_fleet(n, args.seconds, spc)
            if spc == 4:
                per_vehicle_1[n] = t / n
            print(f"{n:>4} {spc:>10} {t * 1e6:>10.2f} {t / n * 1e6:>16.3f} {PHYSICS_DT_S / t:>12.0f}")
    if not args.no_jsbsim:
        js = time_jsbsim(PHYSICS_DT_S, args.seconds)
        if js is None:
            print("jsbsim: not installed (pip install jsbsim) - skipped")
        else:
            print(f"JSBSim c172p at dt {PHYSICS_DT_S} s: {js * 1e6:.2f} us/step "
                  f"({PHYSICS_DT_S / js:.0f}x real time); ours per vehicle-step at N=100: "
                  f"{per_vehicle_1[100] * 1e6:.3f} us, ratio JSBSim/ours "
                  f"{js / per_vehicle_1[100]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
