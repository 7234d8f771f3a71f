"""From a run folder to figures and metrics.json (formation-swarm report DIR).

A run folder holds scenario.toml (the scenario it flew, copied at start) and one
vehicle_<sysid>.tlog per vehicle; everything else is derived from those files alone.

A host's share of a swarm flown over several hosts (formation-swarm run --only) holds
the tlogs of its own vehicles only; its metrics.json names them (``vehicles``) and the
report judges what they show (swarm.report.metrics: followers whose leaders flew here too),
without figures. ``merge`` gathers the hosts' folders into one and judges the whole
swarm: every host's SITL logged on the one simulated clock (the shared start instant),
so the tlogs line up as if one SITL had written them.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from companion.radio import RADIO_FILE, merge_seen
from messages import run_folder
from messages.config import ConfigError
from swarm.report.figures import Painter, write_figures
from swarm.report.logs import read_run
from swarm.report.metrics import metrics, series
from swarm.scenario import file as scenario_mod
from swarm.scenario.faults import JOURNAL
from swarm.scenario.overrides import Overrides

SCENARIO_COPY = run_folder.SCENARIO_COPY


def report(run_dir: Path, mode: str | None = None, pace: dict | None = None,
           extra_failure: str | None = None, vehicles: list[int] | None = None,
           painter: Painter | None = None, figures: bool = True) -> dict:
    """Figures and metrics.json from the folder's logs. ``pace`` (a distributed run's
    swarm.run.pace.Pace) goes into metrics.json, and ``extra_failure`` (the pace
    falling behind) into its failures; a later ``report DIR`` keeps both. ``vehicles``:
    the ones flown into this folder (a host's share), by default what its metrics.json
    says, else all the scenario's. ``painter``: the figures' painter, if the caller
    started one early (swarm.report.figures); else one is started here. ``figures``
    False: none drawn (``formation-swarm run --no-figures``; a later ``report DIR``
    draws them)."""
    run_dir = Path(run_dir)
    sc = scenario_mod.load(run_dir / SCENARIO_COPY, read_mission=False,
                           overrides=Overrides.read(run_dir))
    old = (json.loads((run_dir / "metrics.json").read_text())
           if (run_dir / "metrics.json").exists() else {})
    vehicles = vehicles or old.get("vehicles") or sc.sysids
    missing = [s for s in vehicles if not (run_dir / f"vehicle_{s}.tlog").is_file()]
    if missing:
        raise RuntimeError(f"{run_dir}: no vehicle_<sysid>.tlog for sysid(s) "
                           f"{', '.join(map(str, missing))}")
    tracks = read_run(run_dir, vehicles, sc.companion.origin)
    rs, m = judge(sc, tracks, str(run_dir))
    m["mode"] = mode if mode is not None else old.get("mode")
    if "hosts" in old:        # a merged folder: what each host's own run measured
        m["hosts"] = old["hosts"]
    if pace is None and "pace" in old:
        pace, extra_failure = old["pace"], old.get("pace_failure")
    if pace is not None:
        m["pace"] = pace
    if extra_failure is not None:
        m["pace_failure"] = extra_failure
        m["failures"].append(extra_failure)
        m["passed"] = False
    journal = run_dir / JOURNAL
    if journal.exists():      # what the faults did (swarm.run.lockstep / swarm.run.distributed)
        m["fault_journal"] = json.loads(journal.read_text())
    if (run_dir / RADIO_FILE).exists():   # the radio, and the loss and latency it saw
        m["radio"] = json.loads((run_dir / RADIO_FILE).read_text())
    drawn = figures and set(vehicles) == set(sc.sysids)     # a host's share draws none
    if not drawn and painter is not None:
        painter.close()
    m["figures"] = [p.name for p in write_figures(rs, run_dir, sc.name, painter)] if drawn else []
    (run_dir / run_folder.METRICS).write_text(json.dumps(m, indent=2) + "\n")
    return m


def judge(sc, tracks: dict, where: str) -> tuple:
    """(series, metrics) of a run's tracks (swarm.report.logs): judged on the truth where the
    logs carry it (SIM_STATE), the estimate beside it; the figures show the truth. A
    run folder's report and a campaign's row (swarm.campaign.rows) both judge here."""
    empty = [s for s, tr in tracks.items() if len(tr.t_s) < 2]
    if empty:
        raise RuntimeError(f"{where}: no position telemetry logged for sysid(s) "
                           f"{', '.join(map(str, empty))}")
    truth = {s: tr.truth for s, tr in tracks.items()}
    if all(t is not None and len(t.t_s) >= 2 for t in truth.values()):
        rs = series(sc, truth)
        m = metrics(sc, rs)
        m["judged_on"] = "truth (SIM_STATE)"
        m["estimated"] = estimated_summary(metrics(sc, series(sc, tracks)))
    else:
        rs = series(sc, tracks)
        m = metrics(sc, rs)
        m["judged_on"] = "reported (GLOBAL_POSITION_INT)"
    return rs, m


def estimated_summary(m: dict) -> dict:
    """The formation as its vehicles' EKFs saw it: closest pair and each follower's
    worst errors, from GLOBAL_POSITION_INT (beside the truth's, in metrics.json)."""
    keys = ("slot_err_max_m", "slot_err_rms_m", "distance_err_max_m", "azimuth_err_max_deg",
            "elevation_err_max_deg")
    return {"min_separation_m": m["min_separation_m"],
            "min_separation_t_s": m["min_separation_t_s"],
            "followers": {name: {k: f[k] for k in keys if k in f}
                          for name, f in m["followers"].items()}}


def radio_line(r: dict) -> str:
    """The radio a run flew over and what its companions saw, in one line."""
    seen = r.get("seen", {})

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f} %"

    def ms(x):
        return "-" if x is None else f"{x:.0f} ms"
    return (f"radio {r['class']} (drop {100 * r['drop']:g} %, latency {r['latency_ms']:g} +- "
            f"{r['jitter_ms']:g} ms, {r['bandwidth_Bps']:.0f} B/s a vehicle, seed {r['seed']}): "
            f"seen loss {pct(seen.get('loss'))} of {seen.get('lost', 0) + seen.get('heard', 0)} "
            f"states ({pct(seen.get('link_loss'))} the link's, {pct(seen.get('bus_loss'))} the "
            f"bus's own), mean age {ms(seen.get('age_mean_ms'))}, "
            f"{seen.get('tx_dropped', 0)} own states over budget")


def merge(host_dirs: list[Path], out_dir: Path, painter: Painter | None = None) -> dict:
    """The hosts' folders of one run gathered into ``out_dir`` and judged as one swarm.
    Each must have flown the same scenario (byte for byte) and its own vehicles; a
    host's pace falling behind fails the whole run, as it would on one host."""
    out_dir = Path(out_dir)
    scenario_text: bytes | None = None
    owner: dict[int, Path] = {}
    hosts: dict[str, dict] = {}
    failures: list[str] = []
    for d in map(Path, host_dirs):
        if not (d / SCENARIO_COPY).is_file() or not (d / "metrics.json").is_file():
            raise ConfigError(f"{d}: not a run folder (expected {SCENARIO_COPY} and metrics.json)")
        text = (d / SCENARIO_COPY).read_bytes()
        if scenario_text is not None and text != scenario_text:
            raise ConfigError(f"{d}/{SCENARIO_COPY}: not the scenario of {host_dirs[0]}: "
                              "expected every host to fly the same one")
        scenario_text = text
        m = json.loads((d / "metrics.json").read_text())
        for s in m.get("vehicles", []):
            if s in owner:
                raise ConfigError(f"{d}: vehicle {s} flown by {owner[s]} too: expected each "
                                  "vehicle on one host")
            owner[s] = d
        hosts[str(d)] = {"vehicles": m.get("vehicles", []), "pace": m.get("pace")}
        if m.get("pace_failure"):
            failures.append(f"{d}: {m['pace_failure']}")
    if scenario_text is None:
        raise ConfigError("report: expected one or more run folders")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / SCENARIO_COPY).write_bytes(scenario_text)
    applied = []
    for s, d in owner.items():
        shutil.copyfile(d / f"vehicle_{s}.tlog", out_dir / f"vehicle_{s}.tlog")
    for d in map(Path, host_dirs):
        if (d / JOURNAL).exists():
            applied += json.loads((d / JOURNAL).read_text()).get("applied", [])
    if applied:
        (out_dir / JOURNAL).write_text(json.dumps(
            {"mode": "distributed", "applied": sorted(applied)}, indent=2) + "\n")
    radios = [json.loads((d / RADIO_FILE).read_text()) for d in map(Path, host_dirs)
              if (d / RADIO_FILE).exists()]
    if radios:                # one radio (one scenario); what each host's companions saw
        (out_dir / RADIO_FILE).write_text(json.dumps(
            {**radios[0], "seen": merge_seen([r["seen"] for r in radios])}, indent=2) + "\n")
    (out_dir / run_folder.METRICS).write_text(json.dumps({"hosts": hosts}) + "\n")
    return report(out_dir, "distributed", extra_failure="; ".join(failures) or None,
                  vehicles=sorted(owner), painter=painter)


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
    for name, missing in m.get("not_judged", {}).items():
        lines.append(f"{name:>8} not judged here: no track of {', '.join(missing)} "
                     "(flown on another host; judge the hosts' folders merged)")
    if "radio" in m:
        lines.append(radio_line(m["radio"]))
    until = (m.get("acceptance") or {}).get("until_s")
    span = f"from {m['steady_from_s']:.0f} s " + ("to the end" if until is None
                                                  else f"to {until:.0f} s")
    if m["min_separation_m"] is None:
        lines.append(f"minimum separation: one vehicle only (errors {span})")
    else:
        lines.append(f"minimum separation {m['min_separation_m']:.2f} m at "
                     f"{m['min_separation_t_s']:.1f} s (errors {span})")
    return "\n".join(lines)
