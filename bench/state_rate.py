"""The paper's criteria at several bus state rates, lockstep, side by side.

For each scenario and each rate the scenario is copied with ``[companion]
state_rate_hz`` set (guidance stays at rate_hz), flown by ``formation-swarm run
--lockstep``, and its metrics.json read: the worst follower's steady-state errors, the
minimum separation, and the acceptance verdict, each beside its tolerance. ``--rates
none`` leaves the key out (a baseline tree that has no such key, run with its
PYTHONPATH first on the path).

    python -m bench.state_rate --rates 50 25 20 15 10 5
    cd /tmp/base && PYTHONPATH=/tmp/base python /path/to/repo/bench/state_rate.py --rates none

(the baseline from its own tree: ``python -m`` and a script's folder come before
PYTHONPATH on the path, so run elsewhere the flights would be this tree's).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = ("paper_v5.toml", "paper_v5_leader_mode.toml", "v9_turn.toml", "paper_v5_orbit.toml")


def with_rate(text: str, rate: str) -> str:
    if rate == "none":
        return text
    line = f"state_rate_hz = {float(rate)}\n"
    if "\n[companion]\n" in text:
        return text.replace("\n[companion]\n", "\n[companion]\n" + line, 1)
    at = text.index("\n[[vehicles]]")
    return text[:at] + "\n\n[companion]\n" + line + text[at:]


def fly(config: Path, rate: str, work: Path) -> dict:
    cfg = work / f"{config.stem}_{rate}.toml"
    cfg.write_text(with_rate(config.read_text(), rate))
    out = work / f"{config.stem}_{rate}"
    proc = subprocess.run([sys.executable, "-m", "swarm.cli", "run", str(cfg), "--lockstep",
                           "--out", str(out)], capture_output=True, text=True, env=os.environ)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{cfg}: exit {proc.returncode}\n{proc.stderr}")
    m = json.loads((out / "metrics.json").read_text())
    f = m["followers"].values()
    return {"pass": proc.returncode == 0,
            "d": max(x["distance_err_max_m"] for x in f),
            "az": max(x["azimuth_err_max_deg"] for x in f),
            "el": max(x["elevation_err_max_deg"] for x in f),
            "dv": max(x["diff_speed_max_mps"] for x in f),
            "slot": max(x["slot_err_max_m"] for x in f),
            "sep": m["min_separation_m"],
            "why": [ln.strip() for ln in proc.stdout.splitlines() if "FAIL" in ln or "fail" in ln]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", nargs="+", default=["50", "25", "10", "5"])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenarios:
            config = REPO / "configs" / name
            acc = tomllib.loads(config.read_text())["acceptance"]
            print(f"{name}: acceptance " + ", ".join(f"{k} {v}" for k, v in acc.items()))
            print(f"  {'state Hz':>8} {'accept':>6} {'|d-de| m':>9} {'Az deg':>7} {'El deg':>7} "
                  f"{'|dv| m/s':>9} {'slot m':>7} {'sep m':>6}")
            for rate in args.rates:
                r = fly(config, rate, Path(tmp))
                print(f"  {rate:>8} {'PASS' if r['pass'] else 'FAIL':>6} {r['d']:9.4f} {r['az']:7.3f} "
                      f"{r['el']:7.3f} {r['dv']:9.4f} {r['slot']:7.3f} {r['sep']:6.2f}", flush=True)
                for why in r["why"]:
                    print(f"           {why}")


if __name__ == "__main__":
    main()
