"""The fault table from run folders: fault, what the formation did, worst separation,
time to recover, dropped and refused inputs.

    python -m swarm.report.fault_table RUN_DIR [RUN_DIR ...]

Reads each folder's metrics.json (formation-swarm run / report) and faults.json.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def row(run_dir: Path) -> dict:
    m = json.loads((Path(run_dir) / "metrics.json").read_text())
    j = m.get("fault_journal") or {}
    fol = m["followers"]
    judged = {k: f for k, f in fol.items() if "distance_err_max_m" in f}
    rec = [r for f in judged.values() for r in f.get("recover_s", [])]
    left = [f"{k} left at {f['left_formation_s']:.1f} s" for k, f in fol.items()
            if f.get("left_formation_s") is not None]
    switched = [f"{k}->{f['leader_at_end']}" for k, f in judged.items()
                if f.get("leader_at_end") not in (None, f["leader"])]
    modes = [f"B{s} {mode} {t:.2f} s" for t, s, mode in j.get("mode_changes", [])]
    bus = j.get("bus", {})
    relays = j.get("relays", {})
    dropped = bus.get("dropped", 0) + sum(v for r in relays.values() for k, v in r.items()
                                          if k.startswith("dropped"))
    refused = sum(c.get("states_stale", 0) for c in j.get("controllers", {}).values())
    did = "; ".join(x for x in ("; ".join(left), ", ".join(switched), ", ".join(modes)) if x)
    return {"scenario": m["scenario"], "mode": m.get("mode"), "passed": m["passed"],
            "events": ", ".join(f"{w} @ {t:g} s" for t, w in m.get("events", [])) or "-",
            "did": did or "kept the V",
            "min_sep_m": m["min_separation_m"],
            "recover_s": max((r for r in rec if r is not None), default=None),
            "dist_rms_max_m": max(f["distance_err_rms_m"] for f in judged.values()),
            "dist_err_max_m": max(f["distance_err_max_m"] for f in judged.values()),
            "az_rms_max_deg": max(f["azimuth_err_rms_deg"] for f in judged.values()),
            "el_rms_max_deg": max(f["elevation_err_rms_deg"] for f in judged.values()),
            "dropped": dropped, "refused_stale": refused,
            "refused_setpoints": j.get("setpoints_refused_by_vehicles", 0)}


def main(argv: list[str] | None = None) -> int:
    dirs = sys.argv[1:] if argv is None else argv
    if not dirs:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    print("| scenario | mode | pass | fault | what the formation did | worst sep, m | "
          "recover, s | max RMS dist err, m | max dist err, m | max RMS Az / El, deg | "
          "dropped | refused (stale states / setpoints) |")
    print("|---" * 12 + "|")
    for d in dirs:
        r = row(Path(d))
        rec = "-" if r["recover_s"] is None else f"{r['recover_s']:.1f}"
        print(f"| {r['scenario']} | {r['mode']} | {'yes' if r['passed'] else 'NO'} | "
              f"{r['events']} | {r['did']} | {r['min_sep_m']:.2f} | {rec} | "
              f"{r['dist_rms_max_m']:.3f} | {r['dist_err_max_m']:.3f} | "
              f"{r['az_rms_max_deg']:.2f} / {r['el_rms_max_deg']:.2f} | {r['dropped']} | "
              f"{r['refused_stale']} / {r['refused_setpoints']} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
