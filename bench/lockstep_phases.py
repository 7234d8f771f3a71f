"""Where a lockstep command's wall time goes, phase by phase.

    python -m bench.lockstep_phases [--config configs/paper_v5.toml] [--rounds 3]

Runs `formation-swarm run CONFIG --lockstep --quiet` in a fresh interpreter per round,
as the command itself (this process's own, so it freezes its heap as the console
script does), with marks at the phases of docs/design.md ("How a run uses two
cores"): imports, start-up (the run's first tick), the loop, the figures, and exit
(what the interpreter takes after the command returns). Prints each round's phases in
seconds of wall and the launcher's CPU, and the whole as the parent sees it. A script
that prints figures, not a test: the machine is shared and noisy.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "configs" / "paper_v5.toml"

# Run in the child: the command with marks around the functions that bound its phases.
_CHILD = r"""
import sys, time
T0 = time.perf_counter()
marks = [("start", 0.0, time.process_time())]
def mark(name):
    marks.append((name, time.perf_counter() - T0, time.process_time()))
if __name__ == "__main__":
    import swarm.cli as cli, swarm.report.figures as figures, swarm.run.lockstep as lockstep
    import swarm.report.run_report
    mark("imports")
    run, draw = lockstep.run_lockstep, figures.Painter.draw
    def marked_run(*a, **k):
        started = k["started"]
        def marked_start():
            mark("start-up")
            started()
        k["started"] = marked_start
        try:
            return run(*a, **k)
        finally:
            mark("loop")
    def marked_draw(self, *a, **k):
        mark("report")
        try:
            return draw(self, *a, **k)
        finally:
            mark("figures")
    lockstep.run_lockstep, figures.Painter.draw = marked_run, marked_draw
    sys.argv = ["formation-swarm", "run", sys.argv[1], "--lockstep", "--out", sys.argv[2], "--quiet"]
    try:
        cli.main()
    finally:
        mark("end")
        for name, wall, cpu in marks:
            print(f"MARK {name} {wall:.4f} {cpu:.4f}", file=sys.stderr)
"""


def one_round(config: Path) -> tuple[list[tuple[str, float, float]], float]:
    """(the child's marks (name, wall s, CPU s), the wall the parent saw)."""
    with tempfile.TemporaryDirectory() as d, tempfile.TemporaryFile("w+") as err:
        # stderr to a file, not a pipe: the fork server holds it open after the command
        # exits, and waiting for the pipe's end would time the server's exit too.
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", _CHILD, str(config), d], cwd=REPO,
                       stdout=subprocess.DEVNULL, stderr=err)
        wall = time.perf_counter() - t0
        err.seek(0)
        lines = err.read().splitlines()
    marks = [(p[1], float(p[2]), float(p[3])) for line in lines
             if (p := line.split())[:1] == ["MARK"]]
    return marks, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=PAPER)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"lockstep {args.config.stem}: phases in s of wall (launcher CPU)")
    for k in range(args.rounds):
        marks, wall = one_round(args.config.resolve())
        if len(marks) < 2:
            print(f"  round {k + 1}: no marks (the command failed?)")
            continue
        steps = [f"{name} {w1 - w0:.2f} ({c1 - c0:.2f})"
                 for (_, w0, c0), (name, w1, c1) in zip(marks, marks[1:])]
        print(f"  round {k + 1}: " + ", ".join(steps) +
              f", interpreter start and exit {wall - marks[-1][1]:.2f}; the whole {wall:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
