"""What late and lost bus states cost the formations that turn, lockstep.

    python -m bench.latency [--scenarios v9_turn,...] [--latencies 0,50,150,300,500]
                            [--losses 0,20,40] [--jobs 2]

Each bundled scenario is flown with a ``bus_latency`` fault of the given mean (jitter a
third of it) and a ``bus_drop`` fault of the given loss added to its own file, in
lockstep: deterministic, so each cell is the latency and loss alone. Prints one table
per scenario: whether the scenario's own criteria are met, its worst slot error and the
closest pair, per cell. A script that prints figures, not a test; the runs are
``formation-swarm run CFG --lockstep --quiet`` commands, ``--jobs`` at a time.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ("v9_turn", "v9_s_turn", "paper_v5_orbit", "paper_v5_mission", "v9_mission_px4")


def faults(latency_ms: float, loss: float) -> str:
    """The [[faults]] a cell adds to its scenario (seeded, so the cell is reproducible)."""
    out = ""
    if latency_ms > 0:
        out += (f"\n[[faults]]\nkind = \"bus_latency\"\nmean_ms = {latency_ms:.1f}\n"
                f"jitter_ms = {latency_ms / 3.0:.3f}\nseed = 2\n")
    if loss > 0:
        out += f"\n[[faults]]\nkind = \"bus_drop\"\nfraction = {loss:.2f}\nseed = 1\n"
    return out


def fly(name: str, latency_ms: float, loss: float, work: Path) -> dict:
    """One cell: the scenario's verdict, worst slot error and closest pair. ``work`` holds
    a copy of configs/, so the files a scenario names beside it (missions) are there."""
    cfg = work / "configs" / f"{name}_{latency_ms:g}ms_{loss:g}.toml"
    cfg.write_text((REPO / "configs" / f"{name}.toml").read_text() + faults(latency_ms, loss))
    out = cfg.with_suffix("")
    proc = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(cfg), "--lockstep",
                           "--quiet", "--out", str(out)], capture_output=True, text=True, cwd=REPO)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{cfg}: exit {proc.returncode}\n{proc.stderr}")
    m = json.loads((out / "metrics.json").read_text())
    slot = max((f["slot_err_max_m"] for f in m["followers"].values()), default=float("nan"))
    return {"scenario": name, "latency_ms": latency_ms, "loss": loss,
            "passed": proc.returncode == 0, "slot_err_max_m": slot,
            "min_separation_m": m["min_separation_m"], "failures": m["failures"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--latencies", default="0,50,150,300,500", help="mean latency, ms")
    ap.add_argument("--losses", default="0,20,40", help="loss, %%")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    names = a.scenarios.split(",")
    lats = [float(x) for x in a.latencies.split(",")]
    losses = [float(x) / 100.0 for x in a.losses.split(",")]
    cells = [(n, lat, loss) for n in names for loss in losses for lat in lats]
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(a.jobs) as pool:
        shutil.copytree(REPO / "configs", Path(tmp) / "configs")
        rows = list(pool.map(lambda c: fly(c[0], c[1], c[2], Path(tmp)), cells))
    by = {(r["scenario"], r["latency_ms"], r["loss"]): r for r in rows}
    print("lockstep, ideal navigation; each cell: criteria met (yes/NO), worst slot error m, "
          "closest pair m; latency jitter a third of its mean")
    for n in names:
        print(f"\n{n}")
        print("  loss \\ latency " + "".join(f"{lat:>22.0f} ms" for lat in lats))
        for loss in losses:
            cols = []
            for lat in lats:
                r = by[(n, lat, loss)]
                cols.append(f"{'yes' if r['passed'] else 'NO':>4} {r['slot_err_max_m']:7.2f} "
                            f"{r['min_separation_m']:6.2f}".rjust(25))
            print(f"  {loss * 100:4.0f} %        " + "".join(cols))
    worst = min(rows, key=lambda r: r["min_separation_m"])
    print(f"\nclosest pair of all cells: {worst['min_separation_m']:.2f} m ({worst['scenario']}, "
          f"{worst['latency_ms']:.0f} ms, {worst['loss'] * 100:.0f} %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
