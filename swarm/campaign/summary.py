"""A campaign's summary (campaign.json, the printed lines) and its figures.

The pass rate's 95 % interval is Wilson's score interval (scipy.stats.binomtest(...)
.proportion_ci(method="wilson")): unlike the normal approximation it stays inside
[0, 1] and keeps near its nominal coverage at rates close to 1 with a few hundred runs,
where a campaign's rates live. A scenario's ``[acceptance] pass_rate`` is met when the
interval's lower bound clears it: 200 runs without a failure bound the rate above 0.981,
so a pass rate of 0.99 needs about 400 clean runs.

The worst run is the one closest to failing, or furthest past it: its largest ratio of
a figure to the scenario's bound on it (the bound to the figure for the closest pair),
failed runs first; with no bounds, the largest slot error.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import binomtest

from swarm.campaign.rows import Plan

CONFIDENCE = 0.95
SLOT_PERCENTILES = (50, 95, 99, 100)          # of the worst slot error (100: the largest)
SEPARATION_PERCENTILES = (0, 1, 5, 50)         # of the closest pair (0: the closest)
# (row figure, acceptance key, the figure is a floor rather than a ceiling)
BOUNDS = (("slot_err_max_m", "slot_tol_m", False), ("distance_err_max_m", "distance_tol_m", False),
          ("azimuth_err_max_deg", "azimuth_tol_deg", False),
          ("elevation_err_max_deg", "elevation_tol_deg", False),
          ("diff_speed_max_mps", "diff_speed_max_mps", False),
          ("distance_err_rms_m", "distance_rms_max_m", False),
          ("azimuth_err_rms_deg", "azimuth_rms_max_deg", False),
          ("elevation_err_rms_deg", "elevation_rms_max_deg", False),
          ("settling_time_s", "settle_max_s", False), ("recover_s", "recover_max_s", False),
          ("min_separation_m", "min_separation_m", True))


def severity(row: dict, acceptance) -> float:
    """The row's largest figure-to-bound ratio (above 1: past a bound); inf where a
    bounded figure is missing (never settled, never recovered)."""
    worst = 0.0
    bounded = False
    for fig, key, floor in BOUNDS:
        limit = getattr(acceptance, key)
        if limit is None:
            continue
        bounded = True
        v = row.get(fig)
        if v is None:
            if fig in ("settling_time_s", "recover_s") and row.get("slot_err_max_m") is not None:
                return math.inf
            continue
        ratio = (limit / v if v > 0 else math.inf) if floor else (v / limit if limit > 0 else
                                                                  (math.inf if v > 0 else 0.0))
        worst = max(worst, ratio)
    if not bounded:
        return row.get("slot_err_max_m") or 0.0
    return worst


def worst_row(rows: list[dict], acceptance) -> dict:
    return max(rows, key=lambda r: (not r["passed"], severity(r, acceptance), -r["run"]))


def _percentiles(values: list[float], at: tuple[int, ...]) -> dict[str, float] | None:
    if not values:
        return None
    return {f"p{p}": float(np.percentile(values, p)) for p in at}


def summarize(plan: Plan, rows: list[dict], acceptance, campaign) -> dict:
    """campaign.json's document. ``acceptance``: the scenario's Acceptance (for the
    worst run), ``campaign``: its CampaignAcceptance (pass_rate, campaign_runs)."""
    n = len(rows)
    k = sum(1 for r in rows if r["passed"])
    ci = binomtest(k, n).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
    worst = worst_row(rows, acceptance)
    doc: dict[str, Any] = {
        "scenario": plan.scenario, "runs": n, "passed": k, "pass_rate": k / n,
        "pass_rate_ci95": [float(ci.low), float(ci.high)], "interval": "wilson",
        "slot_err_max_m": _percentiles([r["slot_err_max_m"] for r in rows
                                        if r.get("slot_err_max_m") is not None], SLOT_PERCENTILES),
        "min_separation_m": _percentiles([r["min_separation_m"] for r in rows
                                          if r.get("min_separation_m") is not None],
                                         SEPARATION_PERCENTILES),
        "worst": {"run": worst["run"], "seed": worst["seed"], "passed": worst["passed"],
                  "failures": worst["failures"],
                  "slot_err_max_m": worst.get("slot_err_max_m"),
                  "min_separation_m": worst.get("min_separation_m"),
                  "command": plan.command(worst["run"])},
        "plan": plan.as_dict()}
    if plan.grids:
        doc["grid"] = grid_rates(plan, rows)
    if campaign.pass_rate is not None:
        doc["acceptance"] = {"pass_rate": campaign.pass_rate,
                             "campaign_runs": campaign.campaign_runs,
                             "passed": bool(ci.low >= campaign.pass_rate)}
    return doc


def grid_rates(plan: Plan, rows: list[dict]) -> list[dict]:
    """Each grid cell's runs, passes and Wilson interval."""
    out = []
    for cell in plan.cells():
        mine = [r for r in rows if all(r.get(key) == v for key, v in cell.items())]
        if not mine:
            continue
        k = sum(1 for r in mine if r["passed"])
        ci = binomtest(k, len(mine)).proportion_ci(confidence_level=CONFIDENCE, method="wilson")
        out.append({"cell": cell, "runs": len(mine), "passed": k,
                    "pass_rate_ci95": [float(ci.low), float(ci.high)]})
    return out


def lines(doc: dict) -> list[str]:
    """The printed summary."""
    lo, hi = doc["pass_rate_ci95"]
    out = [f"campaign {doc['scenario']}: {doc['runs']} runs, {doc['passed']} passed: pass rate "
           f"{doc['pass_rate']:.3f} (95 % Wilson interval {lo:.3f} to {hi:.3f})"]
    if doc["slot_err_max_m"]:
        s = doc["slot_err_max_m"]
        out.append(f"worst slot error, m: median {s['p50']:.3f}, 95 % {s['p95']:.3f}, "
                   f"99 % {s['p99']:.3f}, max {s['p100']:.3f}")
    if doc["min_separation_m"]:
        s = doc["min_separation_m"]
        out.append(f"closest pair, m: min {s['p0']:.3f}, 1 % {s['p1']:.3f}, 5 % {s['p5']:.3f}, "
                   f"median {s['p50']:.3f}")
    for g in doc.get("grid", []):
        cell = ", ".join(f"{k} = {v}" for k, v in g["cell"].items())
        glo, ghi = g["pass_rate_ci95"]
        out.append(f"  {cell}: {g['passed']}/{g['runs']} passed ({glo:.3f} to {ghi:.3f})")
    w = doc["worst"]
    figs = ", ".join(f"{name} {w[key]:.3f} m" for name, key in
                     (("slot error", "slot_err_max_m"), ("closest pair", "min_separation_m"))
                     if w.get(key) is not None)
    fails = w["failures"].split("; ") if w["failures"] else []
    said = "; ".join(fails[:2]) + (f" (and {len(fails) - 2} more)" if len(fails) > 2 else "")
    out.append(f"worst run: {w['run']} (seed {w['seed']}): {figs}, "
               f"{'PASS' if w['passed'] else 'FAIL'}" + (f": {said}" if said else ""))
    out.append(f"  re-fly it: {w['command']}")
    return out


def verdict_line(doc: dict) -> str | None:
    acc = doc.get("acceptance")
    if acc is None:
        return None
    lo = doc["pass_rate_ci95"][0]
    return (f"acceptance: {'PASS' if acc['passed'] else 'FAIL'}: pass rate's 95 % lower "
            f"bound {lo:.4f} {'>=' if acc['passed'] else '<'} {acc['pass_rate']}")


def write_figures(plan: Plan, rows: list[dict], doc: dict, acceptance, out: Path) -> list[Path]:
    """campaign_cdf.png (the worst slot error's and the closest pair's CDFs, with the
    scenario's bounds), campaign_vary_<key>.png per varied key (the key against both,
    failed runs red), campaign_grid.png (pass rate per grid cell, with its interval)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, key, bound, label in ((axes[0], "slot_err_max_m", acceptance.slot_tol_m,
                                   "worst slot error over the window, m"),
                                  (axes[1], "min_separation_m", acceptance.min_separation_m,
                                   "closest pair over the run, m")):
        v = np.sort([r[key] for r in rows if r.get(key) is not None])
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post")
        if bound is not None:
            ax.axvline(bound, color="r", ls="--", label=f"bound {bound:g} m")
            ax.legend()
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of runs")
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{plan.scenario}: {len(rows)} runs")
    fig.tight_layout()
    paths.append(out / "campaign_cdf.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    for key, _, _ in plan.varies:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        colour = ["tab:blue" if r["passed"] else "tab:red" for r in rows]
        for ax, fkey, label in ((axes[0], "slot_err_max_m", "worst slot error, m"),
                                (axes[1], "min_separation_m", "closest pair, m")):
            xs = [r[key] for r in rows]
            ys = [r[fkey] if r.get(fkey) is not None else np.nan for r in rows]
            ax.scatter(xs, ys, c=colour, s=12)
            ax.set_xlabel(key)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"{plan.scenario}: {key} drawn per run (red: failed)")
        fig.tight_layout()
        paths.append(out / f"campaign_vary_{key.replace('.', '_')}.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    if doc.get("grid"):
        fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(doc["grid"])), 4))
        names = ["\n".join(f"{k.split('.')[-1]}={v}" for k, v in g["cell"].items())
                 for g in doc["grid"]]
        rate = np.array([g["passed"] / g["runs"] for g in doc["grid"]])
        lo = np.array([g["pass_rate_ci95"][0] for g in doc["grid"]])
        hi = np.array([g["pass_rate_ci95"][1] for g in doc["grid"]])
        ax.bar(range(len(names)), rate)
        ax.errorbar(range(len(names)), rate, yerr=[rate - lo, hi - rate], fmt="none", color="k")
        ax.set_xticks(range(len(names)), names)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("pass rate (95 % Wilson interval)")
        fig.tight_layout()
        paths.append(out / "campaign_grid.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths
