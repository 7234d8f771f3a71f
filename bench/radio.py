"""The bus as a radio (companion.radio): what each class carries, and what the field V
loses over it.

Capacity (no processes, the vehicles' clock simulated): one vehicle's radio is offered
signed states (their real bytes, messages.bus.encode_state) at a state rate for 600 s,
with the class's budget for a swarm of N, its bucket empty at the start (no credit of
depth to spend); a rate is carried when every state gets through the vehicle's queue
and none waits longer than the next state takes to come. A share of states through
would not do: a budget a little short of the rate keeps its queue full, every state
``queue_max_s`` late, while 99 % still get through. Printed: the budget, the bytes a
state costs on the air, the highest rate carried at each N, and the largest swarm that
carries the default 25 Hz and the least rate the companion allows.

Flights (``--fly``): ``paper_v5_field`` distributed at x1 with no radio, over the WiFi
mesh at 20 % loss and 150 ms (configs/faults/paper_v5_field_radio.toml), and with
``--sik`` over the SiK class at its defaults, at 25 Hz and at 10 Hz: worst true slot
error, closest pair (truth), the loss and age the companions saw, and the pace.

The turn (``--turn``): ``v9_turn`` (nine vehicles, ideal GNSS, slots on the leader's
path) distributed at x1 over the SiK class at its defaults with the state rate of
``--turn-sik-hz`` (default 10 Hz), over the WiFi mesh at 20 % loss and 150 +- 5 ms at
its own rate, and over the mesh with no loss and no latency, whose seen loss is the
bus's own (the states the companions' checks never saw on a link that loses none).
Each flight prints the machine's load average before it and its pace: a run that did
not keep x1 says so, and its figures are not the radio's.

Lockstep (``--lockstep-seeds K``): the same loss and latency as the lockstep bus faults
(bus_drop 0.2, bus_latency 150 +- 5 ms; no budget) on ``paper_v5_field`` for navigation
seeds 0..K-1, and on ``v9_turn``, each beside the clean bus: deterministic, so the
difference is the loss and latency alone, over several GNSS error histories.

    python -m bench.radio
    python -m bench.radio --fly --sik
    python -m bench.radio --lockstep-seeds 5
    python -m bench.radio --turn [--turn-sik-hz 10,5] [--turn-mesh-hz 25] [--turn-only NAME]
                              [--turn-speedup 0.5]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from companion.radio import CLASSES, Radio, RadioPort, share_Bps
from companion.scenario import STATE_RATE_HZ
from messages.bus import VehicleState, encode_state
from messages.signing import BusSigner

REPO = Path(__file__).resolve().parent.parent
RATES_HZ = (4.0, 5.0, 10.0, 15.0, 20.0, 25.0, 50.0)
MIN_RATE_HZ = 4.0      # 2 / max_state_age_s (0.5 s): the least companion.scenario allows
SIZES = (2, 5, 9, 15, 31)
SECONDS = 600.0        # long enough for a budget 0.1 % short to show (its queue grows
                       # by 0.6 s of waiting)


def state_bytes(signed: bool = True) -> int:
    st = VehicleState(2, 1, 1.8e9, (1.0, 2.0, -100.0), (15.0, 0.0, 0.0), 47.4, 8.5, 100.0)
    return len(encode_state(st, "bench", BusSigner(bytes(32)) if signed else None))


def through(kind: str, n: int, rate_hz: float, frame_B: int) -> tuple[float, float]:
    """(share of states through the queue, their longest wait in ms) at ``rate_hz``."""
    cls = CLASSES[kind]
    radio = Radio(kind, 0.0, 0.0, 0.0, share_Bps(cls, n), cls.overhead_B, 0.25, 0)
    port = RadioPort(radio, 2)
    port.shaper.tokens_B = 0.0          # no depth to spend: what the budget sustains
    waits = [port.send(1.8e9 + k / rate_hz, frame_B) for k in range(int(SECONDS * rate_hz))]
    sent = [w for w in waits if w is not None]
    return len(sent) / len(waits), 1e3 * max(sent, default=0.0)


def carried(kind: str, n: int, rate_hz: float, frame_B: int) -> bool:
    share, wait_ms = through(kind, n, rate_hz, frame_B)
    return share == 1.0 and wait_ms <= 1e3 / rate_hz


def capacity() -> None:
    frame = state_bytes()
    print(f"a signed state: {frame} B (unsigned {state_bytes(False)} B)")
    for kind, cls in CLASSES.items():
        per_state = frame + cls.overhead_B
        print(f"\n{kind}: {cls.source}; {per_state} B a state on the air "
              f"({frame} + {cls.overhead_B} of overhead)")
        for n in SIZES:
            ok = [r for r in RATES_HZ if carried(kind, n, r, frame)]
            f25, w25 = through(kind, n, STATE_RATE_HZ, frame)
            print(f"  N = {n:3d}: {share_Bps(cls, n):9.0f} B/s a vehicle (budget / state "
                  f"{share_Bps(cls, n) / per_state:.1f} Hz); carries up to "
                  f"{max(ok) if ok else 0:g} Hz of {', '.join(f'{r:g}' for r in RATES_HZ)}; "
                  f"at {STATE_RATE_HZ:g} Hz {100 * f25:.1f} % through, longest wait {w25:.0f} ms")
        for rate in (STATE_RATE_HZ, MIN_RATE_HZ):
            n = 1
            while carried(kind, n + 1, rate, frame) and n < 10_000:
                n += 1
            print(f"  largest swarm carrying {rate:g} Hz: {n} vehicles")


def with_radio(text: str, table: str | None, state_rate_hz: float | None = None) -> str:
    """A scenario's text with a [radio] table (and a state rate) before its vehicles."""
    at = text.index("\n[[vehicles]]")
    extra = ""
    if table:
        extra += f"\n[radio]\n{table}\n"
    if state_rate_hz is not None:
        extra += f"\n[companion]\nstate_rate_hz = {state_rate_hz}\n"
    return text[:at] + "\n" + extra + text[at:]


def fly(name: str, text: str, work: Path, speedup: float = 1.0) -> dict:
    cfg = work / f"{name}.toml"
    cfg.write_text(text)
    out = work / name
    load = os.getloadavg()
    proc = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(cfg), "--speedup", f"{speedup:g}",
                           "--out", str(out), "--quiet"], capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{cfg}: exit {proc.returncode}\n{proc.stderr}")
    m = json.loads((out / "metrics.json").read_text())
    seen = m.get("radio", {}).get("seen", {})
    return {"name": name, "pass": proc.returncode == 0,
            "slot": max(f["slot_err_max_m"] for f in m["followers"].values()),
            "sep": m["min_separation_m"], "loss": seen.get("loss"),
            "age": seen.get("age_mean_ms"), "tx_dropped": seen.get("tx_dropped"),
            "pace": m["pace"]["achieved"] if "pace" in m else None, "load": load,
            "kept": not m.get("pace", {}).get("fell_behind", False),
            "sitl_lag_ms": 1e3 * (m.get("pace", {}).get("sitl") or {}).get("lag_mean_s", 0.0),
            "failures": m["failures"]}


def flights(sik: bool) -> None:
    field = (REPO / "configs" / "paper_v5_field.toml").read_text()
    radio = (REPO / "configs" / "faults" / "paper_v5_field_radio.toml").read_text()
    runs = [("no_radio", field), ("wifi_20pc_150ms", radio)]
    if sik:
        runs += [("sik_25hz", with_radio(field, 'class = "sik_57k6"\nseed = 1')),
                 ("sik_10hz", with_radio(field, 'class = "sik_57k6"\nseed = 1', 10.0))]
    fly_all(runs)


MESH_LOSSY = 'class = "wifi_mesh"\ndrop = 0.2\nlatency_ms = 150.0\njitter_ms = 5.0\nseed = 1'
MESH_CLEAN = 'class = "wifi_mesh"\ndrop = 0.0\nlatency_ms = 0.0\njitter_ms = 0.0\nseed = 1'


def turn_flights(sik_rates_hz: list[float], only: list[str] | None = None,
                 mesh_rates_hz: tuple[float, ...] = (), speedup: float = 1.0) -> None:
    """v9_turn at x1 over SiK (its defaults, each state rate given), the lossy mesh and
    the clean mesh (the bus's own loss), one at a time; ``only``: those of these names."""
    turn = (REPO / "configs" / "v9_turn.toml").read_text()
    runs = [(f"v9_turn_sik_{r:g}hz", with_radio(turn, 'class = "sik_57k6"\nseed = 1', r))
            for r in sik_rates_hz]
    runs += [("v9_turn_wifi_20pc_150ms", with_radio(turn, MESH_LOSSY)),
             ("v9_turn_wifi_clean", with_radio(turn, MESH_CLEAN))]
    runs += [(f"v9_turn_wifi_clean_{r:g}hz", with_radio(turn, MESH_CLEAN, r))
             for r in sik_rates_hz]
    for r in mesh_rates_hz:
        runs += [(f"v9_turn_wifi_20pc_150ms_{r:g}hz", with_radio(turn, MESH_LOSSY, r)),
                 (f"v9_turn_wifi_clean_{r:g}hz", with_radio(turn, MESH_CLEAN, r))]
    if only:
        unknown = set(only) - {name for name, _ in runs}
        if unknown:
            raise SystemExit(f"--turn-only {','.join(sorted(unknown))}: expected some of "
                             f"{', '.join(name for name, _ in runs)}")
        runs = [(name, text) for name, text in runs if name in only]
    fly_all(runs, speedup)


def fly_all(runs: list[tuple[str, str]], speedup: float = 1.0) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in runs:
            r = fly(name, text, Path(tmp), speedup)
            pct = "-" if r["loss"] is None else f"{100 * r['loss']:.1f} %"
            age = "-" if r["age"] is None else f"{r['age']:.0f} ms"
            print(f"{name:16s} {'PASS' if r['pass'] else 'FAIL'}  worst true slot error "
                  f"{r['slot']:.2f} m, closest pair {r['sep']:.2f} m; seen loss {pct}, mean age "
                  f"{age}, own states over budget {r['tx_dropped']}; x{r['pace']:.2f}, SITL "
                  f"lag {r['sitl_lag_ms']:.1f} ms{'' if r['kept'] else ', FELL BEHIND'} "
                  f"(load before {r['load'][0]:.1f} {r['load'][1]:.1f} {r['load'][2]:.1f})", flush=True)
            for f in r["failures"]:
                print(f"    - {f}")


LOSSY_FAULTS = """
[[faults]]
kind = "bus_drop"
fraction = 0.2
seed = 1

[[faults]]
kind = "bus_latency"
mean_ms = 150.0
jitter_ms = 5.0
seed = 2
"""


def _lockstep_run(cfg: Path, text: str) -> tuple[bool, float, float, list[str]]:
    cfg.write_text(text)
    out = cfg.with_suffix("")
    proc = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(cfg), "--lockstep",
                           "--out", str(out), "--quiet"], capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{cfg}: exit {proc.returncode}\n{proc.stderr}")
    m = json.loads((out / "metrics.json").read_text())
    return (proc.returncode == 0, max(f["slot_err_max_m"] for f in m["followers"].values()),
            m["min_separation_m"], m["failures"])


def lockstep(seeds: int) -> None:
    """paper_v5_field on ``seeds`` navigation seeds, and the nine-vehicle turn (ideal GNSS,
    slots on the leader's path), each clean and lossy."""
    field = (REPO / "configs" / "paper_v5_field.toml").read_text()
    turn = (REPO / "configs" / "v9_turn.toml").read_text()
    runs = [(f"paper_v5_field seed {k}", field.replace("seed = 0", f"seed = {k}", 1))
            for k in range(seeds)] + [("v9_turn", turn)]
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, base) in enumerate(runs):
            got = {how: _lockstep_run(Path(tmp) / f"{how}_{i}.toml", text)
                   for how, text in (("clean", base), ("lossy", base + LOSSY_FAULTS))}
            print(f"{name:22s} " + "; ".join(
                f"{how} {'PASS' if ok else 'FAIL'} slot {slot:.2f} m, closest {sep:.2f} m"
                for how, (ok, slot, sep, _) in got.items()))
            for f in got["lossy"][3]:
                print(f"    - lossy: {f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fly", action="store_true", help="also fly paper_v5_field at x1, with "
                    "and without the WiFi mesh at 20 %% loss and 150 ms")
    ap.add_argument("--sik", action="store_true", help="with --fly: over SiK too, 25 and 10 Hz")
    ap.add_argument("--turn", action="store_true", help="also fly v9_turn at x1 over SiK, "
                    "the mesh at 20 %% loss and 150 ms, and the clean mesh")
    ap.add_argument("--turn-sik-hz", default="10", metavar="HZ[,HZ]",
                    help="with --turn: the state rates flown over SiK (default 10)")
    ap.add_argument("--turn-mesh-hz", default="", metavar="HZ[,HZ]",
                    help="with --turn: also the mesh flights at these state rates (default: "
                         "only at the scenario's own, 50 Hz)")
    ap.add_argument("--turn-speedup", type=float, default=1.0, metavar="X",
                    help="with --turn: fly at this speed-up (default 1; the radio keeps the "
                         "vehicles' clock, so a slower run sees the same radio on a machine "
                         "too busy for x1)")
    ap.add_argument("--turn-only", default="", metavar="NAME[,NAME]",
                    help="with --turn: only these flights (the names it prints)")
    ap.add_argument("--lockstep-seeds", type=int, default=0, metavar="K",
                    help="also the lockstep bus faults of the same loss and latency, "
                         "navigation seeds 0..K-1, beside the clean bus")
    args = ap.parse_args()
    capacity()
    if args.fly:
        print()
        flights(args.sik)
    if args.turn:
        print()
        turn_flights([float(x) for x in args.turn_sik_hz.split(",")],
                     [x for x in args.turn_only.split(",") if x],
                     tuple(float(x) for x in args.turn_mesh_hz.split(",") if x),
                     args.turn_speedup)
    if args.lockstep_seeds:
        print()
        lockstep(args.lockstep_seeds)


if __name__ == "__main__":
    main()
