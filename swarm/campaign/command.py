"""formation-swarm campaign: the command (its options are swarm.cli's; docs/campaigns.md).

Checks the plan before anything flies, flies the rows not yet on disk (swarm.campaign.rows),
then writes the summary and figures (swarm.campaign.summary) and prints them; exit 0/1
from [acceptance] pass_rate, 130 on Ctrl-C with every finished row kept.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from messages.config import ConfigError
from messages.distribution import resolve_scenario


def campaign(args) -> int:
    from swarm import children
    children.start(children.PRELOAD + ("swarm.campaign.rows", "swarm.report.run_report"))
    from swarm.campaign import rows as cmp
    from swarm.campaign import summary
    from swarm.scenario import file as scenario_mod
    from swarm.scenario.overrides import Overrides

    path = resolve_scenario(args.config)
    base = Overrides.of(args.set, None, args.scatter_m)
    sc0 = scenario_mod.load(path, overrides=base)
    runs = args.runs if args.runs is not None else sc0.campaign.campaign_runs
    if runs is None:
        raise ConfigError(f"{args.config}: expected --runs N or [acceptance] campaign_runs")
    if not 1 <= runs <= 1_000_000:
        raise ConfigError(f"--runs {runs}: expected 1..1000000")
    jobs = args.jobs if args.jobs is not None else cmp.default_jobs()
    if not 1 <= jobs <= 1024:
        raise ConfigError(f"--jobs {jobs}: expected 1..1024")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: expected > 0 s")
    plan = cmp.Plan(args.config, str(path), runs, base.sets,
                    tuple(cmp.parse_vary(v) for v in args.vary),
                    tuple(cmp.parse_grid(g) for g in args.grid), base.scatter_m, args.duration)
    sc = cmp.check_plan(plan, lambda ov: scenario_mod.load(path, overrides=ov))
    _lockstep_only(sc)
    if args.resume and args.out and Path(args.resume) != Path(args.out):
        raise ConfigError(f"--resume {args.resume} --out {args.out}: expected one folder")
    out = Path(args.resume) if args.resume else cmp.campaign_dir(args.out, sc.name)
    rows = cmp.start_or_resume(plan, out, bool(args.resume))
    rate = sc.campaign.pass_rate
    if rate is not None and runs / (runs + 1.959964 ** 2) < rate:
        print(f"formation-swarm: {runs} runs cannot bound the pass rate above {rate} even "
              f"with no failure (its 95 % lower bound is at most {runs / (runs + 3.8415):.4f})",
              file=sys.stderr)
    done = {r["run"] for r in rows}
    pending = [k for k in range(runs) if k not in done]
    progress = cmp.ProgressLine(runs, len(rows), sum(r["passed"] for r in rows), sys.stderr)
    file = cmp.RowFile(out / cmp.CSV_FILE, plan.columns())
    t0 = time.perf_counter()

    def on_row(row: dict) -> None:
        file.add(row)
        rows.append(row)
        if not args.quiet:
            progress.add(row)
    try:
        cmp.fly_rows(plan, pending, on_row, jobs, args.cluster,
                     out / "runs" if args.keep == "all" else None)
    except KeyboardInterrupt:
        file.close()
        print(f"formation-swarm: campaign interrupted: {len(rows)} of {runs} runs in "
              f"{out / cmp.CSV_FILE}; carry on with --resume {out}", file=sys.stderr)
        return 130
    file.close()
    wall = time.perf_counter() - t0
    rows.sort(key=lambda r: r["run"])
    cmp.write_rows(out / cmp.CSV_FILE, plan.columns(), rows)
    doc = summary.summarize(plan, rows, sc.acceptance, sc.campaign)
    doc["wall_s"] = wall
    doc["jobs"] = None if args.cluster else jobs
    doc["figures"] = [p.name for p in summary.write_figures(plan, rows, doc,
                                                                     sc.acceptance, out)]
    if args.keep == "worst":
        k = doc["worst"]["run"]
        worst_ov = plan.overrides(k)
        cmp.fly_scenario(scenario_mod.load(path, overrides=worst_ov), worst_ov,
                         plan.duration_s, out / "worst")
    (out / "campaign.json").write_text(json.dumps(doc, indent=1) + "\n")
    for line in summary.lines(doc):
        print(line)
    print(f"{len(pending)} runs flown in {wall:.1f} s wall on "
          f"{'the cluster ' + args.cluster if args.cluster else f'{jobs} worker(s)'}; "
          f"{cmp.CSV_FILE}, campaign.json and figures in {out}/")
    verdict = summary.verdict_line(doc)
    if verdict is None:
        return 0
    print(verdict)
    return 0 if doc["acceptance"]["passed"] else 1


def _lockstep_only(sc) -> None:
    """A campaign flies lockstep runs: what a lockstep run refuses is refused first."""
    if sc.companion.radio is not None:
        raise ConfigError(f"{sc.path}: radio.class = {sc.companion.radio.kind!r}: a campaign "
                          "flies lockstep runs, where the radio is not modelled (expected "
                          "no [radio] table)")
