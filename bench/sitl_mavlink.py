"""How many vehicles one formation-sitl process keeps at 1x real time with full telemetry.

    python -m bench.sitl_mavlink [--counts 25,50,75,100] [--seconds 8] [--speedup 1]

Each count runs the real host (Fleet + endpoints + pacing) pinned to one core, every
vehicle streaming PX4's onboard set to its companion port and the normal set to a GCS
port, for ``--seconds`` of wall time. The sinks are sockets of this process that nobody
reads: the kernel still copies every datagram, and receiving is the peers' cost, not the
vehicle's. A count "keeps real time" when the simulated clock trails the wall by less
than one physics step on average and the loop is busy less than ``--max-load`` of the
time (the rest is select() waiting for the next tick). Deadline misses are printed
beside a baseline: the same pacing loop doing no work at all, measured first, because
on a shared VM the scheduler alone stalls a process for 10-150 ms now and then (seen
here: 2-9 % of 5 ms deadlines missed by an idle loop). Prints one line per count and
the largest count that kept up. A script, not a test.
"""
from __future__ import annotations

import argparse
import os
import socket
import sys

import numpy as np


def idle_baseline(seconds: float, period_s: float) -> tuple[float, float, float]:
    """Miss rate, mean and max lag (s) of a pacing loop that does nothing."""
    import time
    t0, lags = time.monotonic(), []
    for k in range(1, int(seconds / period_s) + 1):
        deadline = t0 + k * period_s
        while (now := time.monotonic()) < deadline:
            time.sleep(deadline - now)
        lags.append(time.monotonic() - deadline)
    lag = np.array(lags)
    return float((lag > period_s).mean()), float(lag.mean()), float(lag.max())


def run_count(n: int, seconds: float, speedup: float, airframe, autopilot) -> dict:
    from sitl.launch import LinkOptions, build_host
    from sitl.scenario_file import DEFAULT_ORIGIN, ScenarioSpec, VehicleSpec

    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n + 1)]
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
        ports = [s.getsockname()[1] for s in sinks]
        # A grid 60 m apart, all heading north at 100 m: a formation's worth of traffic.
        vehicles = [VehicleSpec(k + 1, np.array([60.0 * (k // 10), 60.0 * (k % 10), -100.0]),
                                companion_port=ports[k], gcs_port=ports[n]) for k in range(n)]
        host = build_host(ScenarioSpec(DEFAULT_ORIGIN, vehicles), airframe, autopilot,
                          speedup=speedup, links=LinkOptions())
        try:
            stats = host.run(duration_s=seconds * speedup)
            tx = sum(ep.counters["tx_msgs"] for ep in host.endpoints)
            dt = host.fleet.dt_s
            return dict(n=n, ticks=stats.ticks, miss_rate=stats.miss_rate,
                        lag_mean_ms=1e3 * stats.lag_mean_s, lag_max_ms=1e3 * stats.lag_max_s,
                        load=stats.busy_s / max(host.wall_s, 1e-9),
                        msgs_per_s=tx / max(host.wall_s, 1e-9),
                        drift_ms=1e3 * (host.wall_s - host.fleet.time_s / speedup),
                        kept=stats.lag_mean_s < dt / speedup)
        finally:
            host.close()
    finally:
        for s in sinks:
            s.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.sitl_mavlink", description=__doc__)
    p.add_argument("--counts", default="10,25,50,75,100,125,150")
    p.add_argument("--seconds", type=float, default=8.0, help="wall seconds per count")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--max-load", type=float, default=0.85, help="busy fraction allowed")
    p.add_argument("--core", type=int, default=0, help="CPU to pin to (-1: don't pin)")
    args = p.parse_args(argv)

    from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot

    if args.core >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.core})
    airframe, autopilot = load_airframe(DEFAULT_AIRFRAME), load_autopilot(DEFAULT_AUTOPILOT)
    best = None
    period = 0.005 / args.speedup
    miss0, lag0, lagmax0 = idle_baseline(min(args.seconds, 5.0), period)
    print(f"baseline, idle pacing loop: miss {100 * miss0:.2f} %, mean lag {1e3 * lag0:.2f} ms, "
          f"max lag {1e3 * lagmax0:.1f} ms")
    print(f"{'N':>5} {'msgs/s':>8} {'load':>6} {'miss %':>7} {'lag mean ms':>11} "
          f"{'lag max ms':>10} {'drift ms':>9}  1x?")
    for n in (int(c) for c in args.counts.split(",")):
        r = run_count(n, args.seconds, args.speedup, airframe, autopilot)
        ok = r["kept"] and r["load"] < args.max_load
        print(f"{n:>5} {r['msgs_per_s']:>8.0f} {100 * r['load']:>5.0f}% "
              f"{100 * r['miss_rate']:>6.2f}% {r['lag_mean_ms']:>11.2f} {r['lag_max_ms']:>10.1f} "
              f"{r['drift_ms']:>9.1f}  {'yes' if ok else 'NO'}", flush=True)
        if ok:
            best = r
        elif best is not None:
            break
    if best is None:
        print("no count kept real time")
        return 1
    print(f"most vehicles at {args.speedup:g}x real time on one core: {best['n']} "
          f"(deadline-miss rate {100 * best['miss_rate']:.2f} %, "
          f"mean lag {best['lag_mean_ms']:.2f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
