"""Benchmark of whole runs (issue: one command flies the paper's formation).

    python -m bench.swarm_runs [--skip-distributed] [--max-v 5,9,13,17]
    python -m bench.swarm_runs --v101 [--baseline WORKTREE] [--rounds 3]
    python -m bench.swarm_runs --paper-command [--baseline WORKTREE] [--rounds 5]

Prints, for configs/paper_v5.toml:
- lockstep wall time for 60 s simulated, logs, figures and metrics included (in this
  process, after imports; and the whole `formation-swarm run --lockstep` command);
- the distributed mode's real-time margin at speedup 1, 2 and 4: the SITL's deadline
  misses and mean lag (its own summary line), the launcher's view of bus delivery (how
  late each state arrives relative to the earliest-arriving one: transport + companion
  scheduling jitter, offset-free), and whether the run passed its criteria;
- the largest V (5, 9, 13, ... vehicles, front mode, straight and level) the distributed
  mode flies at 1x with every criterion met and the SITL keeping real time (its clock
  on average less than one 5 ms physics step behind the wall; deadline misses are
  printed too, but on this shared VM an idle pacing loop alone misses 4-9 % of 5 ms
  deadlines, see bench.sitl_mavlink).
With --v101 or --paper-command (and nothing else): the whole `formation-swarm run
configs/v101_leader.toml --lockstep` (or paper_v5.toml) command, 60 s simulated, logs,
figures and metrics, wall and CPU seconds each round (the CPU of the command and the
children it waits for: a fork server's children are not among them); with --baseline,
the same command run from an older checkout (`git worktree add /tmp/base COMMIT`) with
PYTHONPATH pointing there, alternating with ours, on this checkout's config.
A script that prints figures, not a test: the machine is shared and noisy.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "configs" / "paper_v5.toml"
V101 = REPO / "configs" / "v101_leader.toml"


# The command as users type it: the console script (``python -m swarm.cli`` differs: a
# fork server runs the main module again, and swarm.cli is imported twice).
_SCRIPT = Path(sys.executable).with_name("formation-swarm")
_COMMAND = [sys.executable, str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-c",
            "import sys; from swarm.cli import main; sys.exit(main())"]


def _session_gone(sid: int, timeout_s: float = 10.0) -> None:
    """Wait until no process of session ``sid`` is left (/proc/PID/stat field 6)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        left = False
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:     # it ended as we looked
                continue
            if int(fields[3]) == sid:
                left = True
                break
        if not left:
            return
        time.sleep(0.01)


def _command_once(root: Path, config: Path) -> tuple[float, float, int]:
    """(wall s, CPU s of the command and its children, exit code) of one lockstep run
    of ``config`` with the code of checkout ``root``, from that checkout's own copy of
    the scenario where it has one (an older reader may not know a newer file's keys)."""
    own = root / config.relative_to(REPO) if config.is_relative_to(REPO) else config
    config = own if own.is_file() else config
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, PYTHONPATH=str(root))
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        p = subprocess.Popen([*_COMMAND, "run", str(config), "--lockstep", "--out", d,
                              "--quiet"], cwd=root, env=env,
                             stdout=subprocess.DEVNULL, start_new_session=True)
        code = p.wait()
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        # Its children that outlive it (a fork server exiting) would take the next round's
        # time, whichever checkout that is: the next round starts when they are gone.
        _session_gone(p.pid)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, code


def command_figures(config: Path, rounds: int, baseline: Path | None, baseline_rounds: int) -> None:
    """The whole lockstep command for ``config``, round by round, alternating with the
    same command from ``baseline`` (an older checkout) when given; medians at the end."""
    print(f"lockstep {config.stem}, whole command (logs + figures + metrics); "
          f"{os.cpu_count()} cores, load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}:")
    ours, base = [], []
    for k in range(rounds):
        wall, cpu, code = _command_once(REPO, config)
        ours.append(wall)
        print(f"  this checkout, round {k + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU, exit {code}")
        if baseline is not None and k < baseline_rounds:
            wall, cpu, code = _command_once(baseline, config)
            base.append(wall)
            print(f"  baseline {baseline}, round {k + 1}: {wall:.2f} s wall, {cpu:.2f} s CPU, "
                  f"exit {code}")
    med = statistics.median
    print(f"  this checkout: median {med(ours):.2f} s, {min(ours):.2f}-{max(ours):.2f} s wall "
          f"over {len(ours)} rounds" + (f"; baseline median {med(base):.2f} s, "
                                         f"{min(base):.2f}-{max(base):.2f} s; ratio of the "
                                         f"medians {med(base) / med(ours):.2f}x" if base else ""))
    print(f"  load average at the end {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


def lockstep_figures() -> dict[str, float]:
    """Lockstep paper_v5: the run and the run with its report in this process (median of
    3, after a warm-up), and the whole command; printed, and returned in seconds."""
    from swarm.report.run_report import SCENARIO_COPY, report
    from swarm.run.lockstep import run_lockstep
    from swarm.scenario import file as scenario_mod

    sc = scenario_mod.load(PAPER)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d)
        shutil.copyfile(PAPER, out / SCENARIO_COPY)
        run_lockstep(sc, out / "warm", 2.0)       # load the compiled kernels once
        samples = []
        for _ in range(3):
            t0 = time.perf_counter()
            run_lockstep(sc, out)
            t1 = time.perf_counter()
            report(out, "lockstep")
            samples.append((t1 - t0, time.perf_counter() - t0))
        samples.sort(key=lambda s: s[1])
        run_s, total_s = samples[1]
        print(f"lockstep paper_v5, 60 s simulated: run {run_s:.2f} s + report = {total_s:.2f} s "
              f"wall (median of 3, in-process)")
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(PAPER), "--lockstep",
                        "--out", str(out / "cmd"), "--quiet"], check=True,
                       stdout=subprocess.DEVNULL)
        command_s = time.perf_counter() - t0
        print(f"  whole command `formation-swarm run configs/paper_v5.toml --lockstep`: "
              f"{command_s:.2f} s wall (interpreter start and imports included)")
    return {"run_s": run_s, "total_s": total_s, "command_s": command_s}


def _sitl_summary(log: Path) -> tuple[float, float, str]:
    text = log.read_text(errors="replace")
    m = re.search(r"missed deadlines (\d+) \(([\d.]+) %\), mean lag ([\d.]+) ms", text)
    if not m:
        return math.nan, math.nan, "no summary"
    return float(m.group(2)), float(m.group(3)), text.strip().splitlines()[-1]


def distributed(config: Path, speedup: float, duration_s: float) -> dict:
    from swarm.report.run_report import SCENARIO_COPY, report
    from swarm.run import distributed as dist
    from swarm.scenario import file as scenario_mod

    sc = scenario_mod.load(config)
    arrivals: list[tuple[float, float]] = []   # (wall receive time, state time_utc_s)
    orig_poll = dist._Watcher.poll

    def poll(self):
        before = {s: st.seq for s, st in self.states.items()}
        orig_poll(self)
        now = time.monotonic()
        for s, st in self.states.items():
            if before.get(s) != st.seq:
                arrivals.append((now, st.time_utc_s))

    dist._Watcher.poll = poll  # type: ignore[method-assign]  # times arrivals in the launcher's own poll
    try:
        with tempfile.TemporaryDirectory() as d:
            out = Path(d)
            shutil.copyfile(config, out / SCENARIO_COPY)
            dist.run_distributed(sc, out, duration_s, speedup)
            m = report(out, "distributed")
            miss, lag, _ = _sitl_summary(out / "sitl.log")
    finally:
        dist._Watcher.poll = orig_poll  # type: ignore[method-assign]
    # Offset-free lateness: wall receive time minus the wall time the sample's simulated
    # time maps to, relative to the earliest arrival. The launcher polls every 50 ms, so
    # this is a bound on the bus's lateness, at 50 ms resolution.
    late = sorted(w - t / speedup for w, t in arrivals)
    rel = [x - late[0] for x in late] if late else [math.nan]
    return {"passed": m["passed"], "failures": m["failures"], "miss_pct": miss,
            "lag_ms": lag, "bus_late_p50_ms": 1e3 * rel[len(rel) // 2],
            "bus_late_p99_ms": 1e3 * rel[int(0.99 * (len(rel) - 1))],
            "min_sep_m": m["min_separation_m"]}


def v_scenario(n: int, path: Path) -> Path:
    """A front-mode V of n vehicles (n odd), 10 m at +-20 deg, straight and level."""
    text = PAPER.read_text()
    head = text[:text.index("[[vehicles]]")].replace('id = "paper_v5"', f'id = "bench_v{n}"')
    head = head.replace("duration_s = 60.0", "duration_s = 40.0")
    rows = []
    az = math.radians(20.0)
    for s in range(1, n + 1):
        k = s // 2                       # rank in its arm
        side = 1 if s % 2 == 0 else -1   # even: left arm (+Az), odd: right arm
        leader = None if s == 1 else (1 if k == 1 else s - 2)
        n_m = -k * 10.0 * math.cos(az) - 3.0 * k
        e_m = -side * k * 10.0 * math.sin(az) - side * 2.0
        rows.append(f"[[vehicles]]\nsysid = {s}\nname = \"B{s}\"\n"
                    + ("" if leader is None else
                       f"leader = {leader}\naz_cmd_deg = {20.0 * side}\nel_cmd_deg = 0.0\n")
                    + f"pos_ned_m = [{n_m:.2f}, {e_m:.2f}, -100.0]\nvel_body_mps = [15.0, 0.0, 0.0]\n")
    acceptance = ("[acceptance]\nfrom_s = 30.0\ndistance_tol_m = 0.5\nazimuth_tol_deg = 2.0\n"
                  "elevation_tol_deg = 2.0\ndiff_speed_max_mps = 0.5\nmin_separation_m = 2.0\n")
    path.write_text(head + "\n".join(rows) + "\n" + acceptance)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--skip-distributed", action="store_true")
    ap.add_argument("--max-v", default="5,9,13,17", help="V sizes to try at 1x")
    ap.add_argument("--skip-margins", action="store_true", help="only the largest-V sweep")
    ap.add_argument("--v101", action="store_true", help="only the 101-vehicle lockstep command")
    ap.add_argument("--paper-command", action="store_true",
                    help="only the paper_v5 lockstep command, round by round")
    ap.add_argument("--baseline", type=Path,
                    help="--v101, --paper-command: an older checkout to run beside ours")
    ap.add_argument("--rounds", type=int, default=3, help="--v101, --paper-command: rounds of ours")
    ap.add_argument("--baseline-rounds", type=int, default=None,
                    help="rounds of the baseline (default: as many as ours; 1 with --v101, "
                         "whose old baselines took minutes a round)")
    args = ap.parse_args(argv)
    if args.v101 or args.paper_command:
        rounds_base = args.baseline_rounds if args.baseline_rounds is not None else (
            1 if args.v101 else args.rounds)
        command_figures(V101 if args.v101 else PAPER, args.rounds, args.baseline, rounds_base)
        return 0
    if not args.skip_margins:
        lockstep_figures()
    if args.skip_distributed:
        return 0
    print("distributed paper_v5, 60 s simulated:")
    for speedup in () if args.skip_margins else (1.0, 2.0, 4.0):
        r = distributed(PAPER, speedup, 60.0)
        print(f"  x{speedup:g}: SITL deadline misses {r['miss_pct']:.2f} %, mean lag "
              f"{r['lag_ms']:.2f} ms; bus lateness p50 {r['bus_late_p50_ms']:.0f} ms, "
              f"p99 {r['bus_late_p99_ms']:.0f} ms (launcher view, 50 ms polling); "
              f"criteria {'PASS' if r['passed'] else 'FAIL ' + '; '.join(r['failures'])}")
    best = None
    with tempfile.TemporaryDirectory() as d:
        for n in (int(x) for x in args.max_v.split(",")):
            r = distributed(v_scenario(n, Path(d) / f"v{n}.toml"), 1.0, 40.0)
            ok = r["passed"] and r["lag_ms"] < 5.0
            print(f"  V of {n} at x1 (40 s): misses {r['miss_pct']:.2f} %, lag {r['lag_ms']:.2f} ms, "
                  f"bus p99 {r['bus_late_p99_ms']:.0f} ms, min separation {r['min_sep_m']:.1f} m, "
                  f"{'PASS' if r['passed'] else 'FAIL ' + '; '.join(r['failures'])}")
            if not ok:
                break
            best = n
    print(f"largest V flown at x1 with every criterion met: {best}")
    print(json.dumps({"largest_v_at_1x": best}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
