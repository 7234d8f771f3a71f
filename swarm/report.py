"""From a run folder to figures and metrics.json (formation-swarm report DIR).

A run folder holds scenario.toml (the scenario it flew, copied at start) and one
vehicle_<sysid>.tlog per vehicle; everything else is derived from those files alone.
"""
from __future__ import annotations

import json
from pathlib import Path

from swarm import scenario as scenario_mod
from swarm.faults import JOURNAL
from swarm.figures import write_figures
from swarm.logs import read_run
from swarm.metrics import metrics, series

SCENARIO_COPY = "scenario.toml"


def report(run_dir: Path, mode: str | None = None, pace: dict | None = None,
           extra_failure: str | None = None) -> dict:
    """Figures and metrics.json from the folder's logs. ``pace`` (a distributed run's
    swarm.distributed.Pace) goes into metrics.json, and ``extra_failure`` (the pace
    falling behind) into its failures; a later ``report DIR`` keeps both."""
    run_dir = Path(run_dir)
    sc = scenario_mod.load(run_dir / SCENARIO_COPY)
    tracks = read_run(run_dir, sc.sysids, sc.companion.origin)
    empty = [s for s, tr in tracks.items() if len(tr.t_s) < 2]
    if empty:
        raise RuntimeError(f"{run_dir}: no position telemetry logged for sysid(s) "
                           f"{', '.join(map(str, empty))}")
    rs = series(sc, tracks)
    m = metrics(sc, rs)
    old = (json.loads((run_dir / "metrics.json").read_text())
           if (run_dir / "metrics.json").exists() else {})
    m["mode"] = mode if mode is not None else old.get("mode")
    if pace is None and "pace" in old:
        pace, extra_failure = old["pace"], old.get("pace_failure")
    if pace is not None:
        m["pace"] = pace
    if extra_failure is not None:
        m["pace_failure"] = extra_failure
        m["failures"].append(extra_failure)
        m["passed"] = False
    journal = run_dir / JOURNAL
    if journal.exists():      # what the faults did (swarm.lockstep / swarm.distributed)
        m["fault_journal"] = json.loads(journal.read_text())
    m["figures"] = [p.name for p in write_figures(rs, run_dir, sc.name)]
    (run_dir / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    return m


def summary(m: dict) -> str:
    lines = [f"{'follower':>8} {'leader':>6} {'settle s':>8} {'|d-de| max':>10} "
             f"{'Az err max':>10} {'El err max':>10} {'|dv| max':>8} {'slot err max':>12}"]
    for name, f in m["followers"].items():
        st = "-" if f["settling_time_s"] is None else f"{f['settling_time_s']:.1f}"
        if "distance_err_max_m" not in f:
            lines.append(f"{name:>8} {f['leader']:>6} left the formation at "
                         f"{f['left_formation_s']:.1f} s")
            continue
        # After a departure the errors are against the new leader: show that one.
        lead = f.get("leader_at_end") or f["leader"]
        lines.append(f"{name:>8} {lead:>6} {st:>8} {f['distance_err_max_m']:>10.3f} "
                     f"{f['azimuth_err_max_deg']:>10.3f} {f['elevation_err_max_deg']:>10.3f} "
                     f"{f['diff_speed_max_mps']:>8.3f} {f['slot_err_max_m']:>12.3f}")
    lines.append(f"minimum separation {m['min_separation_m']:.2f} m at "
                 f"{m['min_separation_t_s']:.1f} s (errors from {m['steady_from_s']:.0f} s "
                 "to the end)")
    return "\n".join(lines)
