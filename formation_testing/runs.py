"""A whole scenario flown by formation-swarm for a test: its run folder and metrics.

It runs in the test's own process (``swarm.cli.main``), so a lockstep run costs no
process start-up and a distributed run's children are the test process's own: they end
with it (messages/lifecycle.py) even if the test process is killed.
"""
from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence


@dataclass
class RunResult:
    returncode: int       # 0 all criteria met, 1 one failed (or a process did), 2 bad input
    run_dir: Path         # tlogs, figures, metrics.json, scenario.toml (docs/cli.md's table)
    metrics: dict[str, Any] | None    # metrics.json, None if the run wrote none
    output: str           # what formation-swarm printed, stdout and stderr

    @property
    def passed(self) -> bool:
        return self.returncode == 0


def run_scenario(run_dir: Path, scenario: str | Path = "paper_v5", lockstep: bool = True,
                 duration_s: float | None = None, speedup: float = 1.0,
                 extra_args: Sequence[str] = ()) -> RunResult:
    """``formation-swarm run SCENARIO --out RUN_DIR --quiet`` (a file or a bundled name)."""
    from swarm.cli import main

    args = ["run", str(scenario), "--out", str(run_dir), "--quiet"]
    if lockstep:
        args.append("--lockstep")
    else:
        args += ["--speedup", repr(float(speedup))]
    if duration_s is not None:
        args += ["--duration", repr(float(duration_s))]
    args += list(extra_args)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        try:
            code = main(args)
        except SystemExit as e:          # argparse refusing an option: a result, not an exit
            code = e.code if isinstance(e.code, int) else 2
    metrics_file = run_dir / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else None
    return RunResult(code, run_dir, metrics, out.getvalue())
