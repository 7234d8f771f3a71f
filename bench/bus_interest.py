"""Inbound bus messages per companion, at N = 5, 21 and 51, at constant density.

    python bench/bus_interest.py [--seconds 3] [--sizes 5 21 51]

A V of N vehicles flying north at 15 m/s, front mode, 10 m between a vehicle and the
one ahead of it in its arm, arms at 20 deg (B1 leads, even sysids the left arm, odd the
right). Real Zenoh sessions on loopback (peer mode, multicast off): one session
publishes the states of every vehicle but three, each on the key of the cell it is in
(companion.interest: the cell tracked with its hysteresis, as a companion does); the
three measured vehicles, B1, the middle and the last of the left arm, are BusNodes that
publish their own state and listen as a companion would. Measured, per second of the
scenario's time (the loop's 50 Hz ticks; it prints how well it kept them): the states
each took in, i.e. the samples its subscribers delivered less the local copies of one
sample that matched two of them (a leader in its own block; Zenoh sends a session one
copy of a sample and hands it to each matching subscriber there), with those copies
in brackets.

Three set-ups side by side: every state at 50 Hz (the layout before interest: each
companion took every other's state), the interest at 50 Hz (its effect alone), and
the interest at the default [companion] state_rate_hz. The cell size is the one the
paper's parameters give at each rate (d_N 5 m, speed_max_mps 37).
"""
from __future__ import annotations

import argparse
import math
import socket
import time

from companion.bus_node import BusNode, ZenohOptions, zenoh_config
from companion.graph import FormationGraph, VehicleNode
from companion.guidance import GuidanceParams, Slot
from companion.interest import Interest, StateGate
from companion.scenario import CompanionSettings
from messages.bus import VehicleState, encode_state, state_key

SWARM = "bench_interest"
SPACING_M = 10.0
ARM_DEG = 20.0
SPEED_MPS = 15.0
GUIDANCE_HZ = 50.0
T0_UTC_S = 1_767_225_600.0


def v_graph(n: int) -> FormationGraph:
    nodes = [VehicleNode(1, "B1", None, None)]
    for k in range(2, n + 1):
        lead = k - 2 if k > 3 else 1
        az = math.radians(ARM_DEG if k % 2 == 0 else -ARM_DEG)
        nodes.append(VehicleNode(k, f"B{k}", lead, Slot(SPACING_M, az, 0.0)))
    return FormationGraph(tuple(nodes))


def v_position(k: int, t_s: float) -> tuple[float, float, float]:
    """Vehicle k's place in the V at time t (NED; Az > 0 is the leader's left, west)."""
    rank = k // 2                      # 0 for B1, then 1, 1, 2, 2, ...
    side = -1.0 if k % 2 == 0 else 1.0
    a = math.radians(ARM_DEG)
    return (-SPACING_M * rank * math.cos(a) + SPEED_MPS * t_s,
            side * SPACING_M * rank * math.sin(a), -100.0)


def _free_tcp() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def measure(n: int, rate_hz: float, interest_on: bool,
            seconds: float) -> tuple[dict[int, tuple[float, float]], float]:
    """Each measured vehicle's (states in, local copies) per second of scenario time, and
    the ticks per wall second the loop kept."""
    graph = v_graph(n)
    settings = CompanionSettings()
    params = GuidanceParams()
    measured = [1, n - 1 if (n - 1) % 2 == 0 else n, (n // 4) * 2 or 2]
    measured = sorted(set(measured))
    interests = {k: Interest.for_vehicle(graph, k, params.d_n_m, settings.speed_max_mps, rate_hz)
                 for k in range(1, n + 1)}
    gates = {k: StateGate(rate_hz, 1.0 / GUIDANCE_HZ) for k in range(1, n + 1)}
    port = _free_tcp()
    hub = BusNode(zenoh_config(ZenohOptions(listen=[f"tcp/127.0.0.1:{port}"], multicast=False), 1.0),
                  SWARM, 254)
    nodes = {k: BusNode(zenoh_config(ZenohOptions(connect=[f"tcp/127.0.0.1:{port}"],
                                                  multicast=False), 1.0),
                        SWARM, k, listen_all=not interest_on) for k in measured}
    seqs = dict.fromkeys(range(1, n + 1), 0)
    try:
        warm_s, tick = 1.0, 1.0 / GUIDANCE_HZ
        t_start = time.monotonic()
        rx0: dict[int, tuple[int, int]] = {}
        w0, k0 = 0.0, 0
        k_tick = 0
        while (now := time.monotonic()) < t_start + warm_s + seconds:
            if not rx0 and now >= t_start + warm_s:
                rx0 = {k: (nodes[k].counters["state_rx"], nodes[k].counters["bus_duplicates"])
                       for k in measured}
                w0, k0 = now, k_tick
            t_s = k_tick * tick
            utc = T0_UTC_S + t_s
            for k in range(1, n + 1):
                pos = v_position(k, t_s)
                it = interests[k]
                it.update(pos, graph.leader_of(k))
                if not gates[k].due(utc):
                    continue
                seqs[k] += 1
                assert it.cell is not None
                st = VehicleState(k, seqs[k], utc, pos, (SPEED_MPS, 0.0, 0.0), 47.4, 8.5, 100.0)
                if k in nodes:
                    nodes[k].publish_state(st, it.cell)
                else:
                    hub.session.put(state_key(SWARM, k, it.cell), encode_state(st, SWARM),
                                    express=True)
            for k in measured:
                if interest_on:
                    nodes[k].listen(interests[k].sysids, interests[k].cells)
                nodes[k].drain()
            k_tick += 1
            time.sleep(max(0.0, t_start + k_tick * tick - time.monotonic()))
        wall = time.monotonic() - w0
        sim_s = (k_tick - k0) * tick
        out = {}
        for k in measured:
            c = nodes[k].counters
            rx, dup = c["state_rx"] - rx0[k][0], c["bus_duplicates"] - rx0[k][1]
            out[k] = ((rx - dup) / sim_s, dup / sim_s)
        return out, (k_tick - k0) / wall
    finally:
        for node in nodes.values():
            node.close()
        hub.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5, 21, 51])
    args = ap.parse_args()
    default_hz = CompanionSettings().state_rate_hz
    setups = [("all states, 50 Hz", GUIDANCE_HZ, False), ("interest, 50 Hz", GUIDANCE_HZ, True),
              (f"interest, {default_hz:g} Hz (default)", default_hz, True)]
    print("inbound states/s per companion (local copies of one sample in brackets): B1, the "
          f"middle and the tail of the left arm; {args.seconds:g} s each")
    for n in args.sizes:
        for name, rate, on in setups:
            r, pace = measure(n, rate, on, args.seconds)
            figures = "  ".join(f"B{k}: {v:5.0f} ({d:3.0f})" for k, (v, d) in sorted(r.items()))
            print(f"  N = {n:2d}  {name:<26} {figures}   (ticks {pace:4.1f}/s of {GUIDANCE_HZ:g})",
                  flush=True)


if __name__ == "__main__":
    main()
