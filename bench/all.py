"""The quick set of benchmarks, printed as docs/performance.md's table.

    python -m bench.all [--only KEY,KEY...]

Runs the fast options of the other bench scripts one after another (about four minutes
on the 2-core development machine, seven when others load it), their own output on
stderr, then prints on stdout the line naming the machine and the date and one table
row a figure:
| figure | value | what it means for you | command |, the command being the one that
reproduces that figure alone. Nothing is compared with an older tree and nothing is
asserted: the figures are this tree's on this machine now, with the machine's noise.
``--only`` picks rows by key (kernel, sitl, lockstep, distributed, companion, bus,
state_rate, signing); the rows of docs/performance.md's quick set that a run did not
measure are then listed on stderr, so an older figure is not taken for a new one.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = ".venv/bin/python"


@dataclass(frozen=True)
class Row:
    key: str
    figure: str
    meaning: str
    command: str
    measure: Callable[[], str]          # the value column, measured now


def _child(args: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    """A command of this tree run from the repository root, as the row's command is."""
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout_s)


def kernel() -> str:
    from bench.sitl_kernel import time_fleet
    from sitl.fleet import PHYSICS_DT_S
    parts = []
    for n in (5, 100):
        t = time_fleet(n, 10.0, 1)
        parts.append(f"N = {n}: {PHYSICS_DT_S / t:.0f}× real time ({t / n * 1e6:.1f} µs per vehicle-step)")
    return "; ".join(parts)


def sitl_vehicles() -> str:
    r = _child(["-m", "bench.sitl_mavlink", "--counts", "100", "--seconds", "6"], 120)
    base = re.search(r"idle pacing loop: miss ([\d.]+) %", r.stdout)
    row = re.search(r"^\s*100\s+(\d+)\s+(\d+)%\s+([\d.]+)%\s+([\d.]+)\s+[\d.]+\s+-?[\d.]+\s+(yes|NO)",
                    r.stdout, re.M)
    if not row:
        return f"not measured (bench.sitl_mavlink exit {r.returncode})"
    msgs, load, miss, lag, kept = row.groups()
    verdict = "kept at 1×" if kept == "yes" else "not kept at 1× this time"
    idle = f", an idle pacing loop missed {base.group(1)} %" if base else ""
    return (f"100 vehicles {verdict}: loop busy {load} %, deadline misses {miss} %{idle}, "
            f"mean lag {lag} ms, {int(msgs):,} messages/s")


def lockstep() -> str:
    from bench.swarm_runs import lockstep_figures
    f = lockstep_figures()
    return (f"{f['total_s']:.2f} s in process (run {f['run_s']:.2f} s + report), "
            f"{f['command_s']:.2f} s as a command")


def distributed() -> str:
    with tempfile.TemporaryDirectory() as d:
        # Not --quiet: that prints the verdict alone, and the pace line is read here.
        r = _child(["-m", "swarm.cli", "run", "configs/paper_v5.toml", "--speedup", "4",
                    "--out", str(Path(d) / "run")], 180)
    pace = re.search(r"real-time factor x([\d.]+) achieved", r.stdout)
    sitl = re.search(r"missed deadlines ([\d.]+) %, mean lag ([\d.]+) ms", r.stdout)
    if not pace:
        return f"not measured (exit {r.returncode})"
    verdict = {0: "criteria met", 1: "criteria failed"}.get(r.returncode, f"exit {r.returncode}")
    sitl_part = f", SITL deadline misses {sitl.group(1)} %, mean lag {sitl.group(2)} ms" if sitl else ""
    return f"×{pace.group(1)} of real time achieved{sitl_part}, {verdict}"


def companion() -> str:
    from bench.companion_loop import run
    from companion.scenario import CompanionSettings
    peer_every = max(1, round(50.0 / CompanionSettings().state_rate_hz))
    floor = run(10.0, 10, 50.0, floor=True, peer_every=peer_every)
    mine = run(10.0, 10, 50.0, peer_every=peer_every)
    return (f"latency median {mine['lat_median_us'] / 1e3:.2f} ms, p99 {mine['lat_p99_us'] / 1e3:.2f} ms; "
            f"CPU {100 * mine['cpu_share']:.1f} % of one core (the I/O-only floor "
            f"{100 * floor['cpu_share']:.1f} %); RSS {mine.get('VmRSS', 0) / 1024:.0f} MiB")


def bus() -> str:
    from bench.bus_interest import GUIDANCE_HZ, measure
    from companion.scenario import CompanionSettings
    rate = CompanionSettings().state_rate_hz
    interest, every = [], []
    for n in (5, 21, 51):
        r, _ = measure(n, rate, True, 3.0)
        interest.append(max(v for v, _ in r.values()))
        r, _ = measure(n, GUIDANCE_HZ, False, 3.0)
        every.append(max(v for v, _ in r.values()))
    return (f"worst of B1, mid-arm and tail at the default {rate:g} Hz: "
            f"{' / '.join(f'{x:.0f}' for x in interest)} a second; every state at "
            f"{GUIDANCE_HZ:g} Hz would be {' / '.join(f'{x:.0f}' for x in every)}")


def state_rate() -> str:
    from bench.state_rate import SCENARIOS, fly
    from companion.scenario import CompanionSettings
    rate = f"{CompanionSettings().state_rate_hz:g}"
    with tempfile.TemporaryDirectory() as d:
        results = {s: fly(REPO / "configs" / s, rate, Path(d)) for s in SCENARIOS}
    failed = [s.removesuffix(".toml") for s, r in results.items() if not r["pass"]]
    turn = results["v9_turn.toml"]
    head = "all four met" if not failed else f"failed: {', '.join(failed)}"
    return (f"{head} at {rate} Hz; `v9_turn`, the closest, {turn['d']:.2f} m off its distance "
            f"and {turn['slot']:.2f} m off its slot (tolerances 2 m and 2.5 m)")


def signing() -> str:
    r = _child(["-m", "pytest", "-s", "-q", "-p", "no:cacheprovider",
                "tests/test_security_codec.py", "-k", "cost"], 120)
    m = re.search(r"encode ([\d.]+) us unsigned, ([\d.]+) us signed; check ([\d.]+) us unsigned, "
                  r"([\d.]+) us signed", r.stdout)
    if not m:
        return f"not measured (pytest exit {r.returncode})"
    e0, e1, c0, c1 = m.groups()
    return f"encode {e0} → {e1} µs, check {c0} → {c1} µs"


ROWS = [
    Row("kernel", "6-DOF + autopilot, one physics step per call, 5 and 100 vehicles",
        "the plant is cheap: at 1× a 100-vehicle swarm's physics takes a small share of one "
        "core, so what limits a run is the MAVLink and Zenoh traffic around it",
        f"`{PY} -m bench.sitl_kernel --seconds 10 --no-jsbsim`", kernel),
    Row("sitl", "100 vehicles in one `formation-sitl` at 1× with full telemetry, one core",
        "whether one SITL process can stream PX4's onboard set for 100 aircraft at 1× here; "
        "on a busy machine it falls behind, and says so in its lag and misses",
        f"`{PY} -m bench.sitl_mavlink --counts 100 --seconds 6`", sitl_vehicles),
    Row("lockstep", "lockstep `paper_v5`, 60 s simulated, logs, figures and metrics",
        "the paper's V flown and judged in seconds, the same bytes every time",
        f"`{PY} -m bench.swarm_runs --skip-distributed`", lockstep),
    Row("distributed", "distributed `paper_v5` at ×4 (the README's first command at twice its speed-up)",
        "how fast the six processes and the Zenoh bus go here; a run that could not keep up "
        "fails and says so (a lower `--speedup`, or `--lockstep`)",
        "`.venv/bin/formation-swarm run configs/paper_v5.toml --speedup 4`", distributed),
    Row("companion", "companion at 50 Hz guidance with 10 peers: own fix → setpoint, CPU, memory",
        "a setpoint leaves within a millisecond or so of its fix, inside one 20 ms tick; "
        "much of the CPU is the I/O alone, which no guidance change can save",
        f"`{PY} -m bench.companion_loop --rounds 1`", companion),
    Row("bus", "inbound bus states per companion, a V at 10 m spacing, N = 5 / 21 / 51",
        "a companion's bus load stays flat as the swarm grows", f"`{PY} -m bench.bus_interest`", bus),
    Row("state_rate", "the criteria of four bundled scenarios at the default bus state rate, lockstep",
        "the default rate keeps every criterion, with margin: formations that turn hold down "
        "to 10 Hz ([companion.md](companion.md#the-bus-who-hears-whom))",
        f"`{PY} -m bench.state_rate --rates 25`", state_rate),
    Row("signing", "bus state signing per message (unsigned → signed)",
        "signing costs some µs a state, nothing beside a 20 ms tick: keep the bus signed",
        f"`{PY} -m pytest -s -q tests/test_security_codec.py -k cost`", signing),
]


def machine_line(minutes: float, load_start: float) -> str:
    """The machine, the date and how busy the machine was: a figure's noise is its own."""
    return (f"Measured on {datetime.date.today().isoformat()}, {os.cpu_count()} cores "
            f"({platform.machine()}, Python {platform.python_version()}), shared with other "
            f"work and noisy (±15–30 % between runs; 1-minute load average {load_start:.1f} "
            f"at the start, {os.getloadavg()[0]:.1f} at the end), `python -m bench.all` "
            f"taking {minutes:.1f} min.")


def table(rows: list[tuple[Row, str]]) -> str:
    lines = ["| figure | value | what it means for you | command |", "|---|---|---|---|"]
    lines += [f"| {r.figure} | {value} | {r.meaning} | {r.command} |" for r, value in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.all", description=__doc__.split("\n")[0])
    ap.add_argument("--only", default="", help="comma-separated row keys (default: every row)")
    args = ap.parse_args(argv)
    keys = [k for k in args.only.split(",") if k]
    unknown = set(keys) - {r.key for r in ROWS}
    if unknown:
        print(f"--only: unknown {', '.join(sorted(unknown))}; expected some of "
              f"{', '.join(r.key for r in ROWS)}", file=sys.stderr)
        return 2
    t0, load0 = time.monotonic(), os.getloadavg()[0]
    done = []
    for row in ROWS:
        if keys and row.key not in keys:
            continue
        print(f"bench.all: {row.key} ...", file=sys.stderr, flush=True)
        with contextlib.redirect_stdout(sys.stderr):   # the scripts' own lines
            done.append((row, row.measure()))
    print(machine_line((time.monotonic() - t0) / 60.0, load0))
    print()
    print(table(done))
    stale = not_remeasured(PAGE.read_text(), [r.figure for r, _ in done])
    if stale:               # on stderr: stdout stays the table to paste
        print("Not re-measured by this run (docs/performance.md's quick set still shows "
              "an older value):", file=sys.stderr)
        for figure in stale:
            print(f"- {figure}", file=sys.stderr)
    return 0


PAGE = REPO / "docs" / "performance.md"


def not_remeasured(page: str, measured: list[str]) -> list[str]:
    """The figures of the page's quick-set table that this run did not measure (a row
    left out with --only, or one no longer in ROWS): their values are older."""
    quick = page.split("## The quick set", 1)[-1].split("\n## ", 1)[0]
    figures = [line.split("|")[1].strip() for line in quick.splitlines()
               if line.startswith("| ") and not line.startswith(("| figure", "|---"))]
    return [f for f in figures if f not in measured]


if __name__ == "__main__":
    raise SystemExit(main())
