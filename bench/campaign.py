"""Benchmark of campaigns (issue: a scenario flown over many seeds and conditions).

    python -m bench.campaign [--runs 100] [--loop-sample 10] [--jobs J] [--v31-runs 20]
                             [--keep DIR]

Prints, side by side in one session:
- the wall time of ``formation-swarm campaign paper_v5_field --runs N --quiet`` (the
  console script, a fresh folder each time);
- the wall time of N ``formation-swarm run paper_v5_field --lockstep --quiet --seed K``
  commands in a loop, measured on ``--loop-sample`` of them (half before the campaign,
  half after, so both meet the same machine) and scaled to N, and the ratio;
- the wall time of a ``--v31-runs`` campaign of v31_leader (31 vehicles);
- the load average before and after: the machine is shared and the figures move with it.
``--keep DIR``: the paper_v5_field campaign's folder is DIR, kept (``--resume`` it).
A script that prints figures, not a test.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCRIPT = Path(sys.executable).with_name("formation-swarm")


def _timed(argv: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(argv)}: exit {r.returncode}\n{r.stderr}")
    return wall


def _loop(tmp: Path, seeds: range) -> list[float]:
    return [_timed([str(SCRIPT), "run", "paper_v5_field", "--lockstep", "--quiet", "--seed",
                    str(k), "--out", str(tmp / f"run_{k}")]) for k in seeds]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--loop-sample", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--v31-runs", type=int, default=20)
    ap.add_argument("--keep", metavar="DIR", help="keep the paper_v5_field campaign's folder here")
    args = ap.parse_args()
    jobs = [] if args.jobs is None else ["--jobs", str(args.jobs)]
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as d:
        tmp = Path(d)
        half = args.loop_sample // 2
        loop = _loop(tmp, range(half))
        campaign = _timed([str(SCRIPT), "campaign", "paper_v5_field", "--runs", str(args.runs),
                           "--quiet", "--out", args.keep or str(tmp / "campaign"), *jobs])
        loop += _loop(tmp, range(half, args.loop_sample))
        scaled = statistics.mean(loop) * args.runs
        print(f"campaign paper_v5_field --runs {args.runs}: {campaign:.1f} s wall "
              f"({campaign / args.runs:.2f} s a run)")
        print(f"{args.loop_sample} `run paper_v5_field --lockstep --quiet --seed K` commands: "
              f"{min(loop):.2f}-{max(loop):.2f} s each, mean {statistics.mean(loop):.2f} s; "
              f"scaled to {args.runs}: {scaled:.0f} s; the campaign {scaled / campaign:.1f}x quicker",
              flush=True)
        if args.v31_runs:
            v31 = _timed([str(SCRIPT), "campaign", "v31_leader", "--runs", str(args.v31_runs),
                          "--quiet", "--out", str(tmp / "v31"), *jobs])
            print(f"campaign v31_leader --runs {args.v31_runs}: {v31:.1f} s wall "
                  f"({v31 / args.v31_runs:.2f} s a run)")
    print(f"load average at end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
