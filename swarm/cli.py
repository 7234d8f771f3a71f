"""formation-swarm: fly a scenario with one command, and report on it.

    formation-swarm run SCENARIO [--lockstep] [--speedup X] [--duration S] [--out DIR]
                                 [--insecure | --bus-key FILE] [--quiet]
                                 [--only K,K... --zenoh-connect EP --start-utc T
                                  [--zenoh-config FILE]]
                                 [--watch [--watch-port P] [--watch-listen ADDR]]
                                 [--set KEY=VALUE]... [--seed K] [--scatter-m X]
    formation-swarm campaign SCENARIO [--runs N] [--out DIR] [--jobs J] [--vary KEY=LO:HI]...
                                      [--grid KEY=A,B,C]... [--keep none|worst|all]
                                      [--resume DIR] [--cluster ADDRESS] [--set KEY=VALUE]...
                                      [--scatter-m X] [--duration S] [--quiet]
    formation-swarm watch [SCENARIO] [--swarm ID] --zenoh-connect EP [--zenoh-config FILE]
                          [--bus-key FILE] [--port P] [--listen ADDR]
    formation-swarm view RUN_DIR [--port P] [--listen ADDR] [--speed X]
    formation-swarm router --listen EP [--listen EP]... [--zenoh-config FILE] [--lease S]
                           [--rx-workers N]
    formation-swarm report DIR [DIR... --out MERGED] [--mcap]
    formation-swarm scenarios
    formation-swarm init DIR [--force]
    formation-swarm new NAME --shape v|echelon|line --vehicles N --spacing M [--mode front|leader]

`run` flies every vehicle of the scenario: by default as real processes (one
formation-sitl for all vehicles, one formation-companion per vehicle, on loopback UDP
and a Zenoh bus through a router the launcher opens on a free loopback port, every
companion its client: nothing else to install or start); with --lockstep in this one
process, deterministic and as fast as the machine allows. Either way it writes one
.tlog per vehicle, the paper's figures and metrics.json into the run folder, prints the
acceptance verdict and exits 0 only if every criterion of the scenario holds (1
otherwise, 2 for a bad config or option). SCENARIO is a TOML file, or the name of a
scenario bundled with the package (`scenarios` lists them, `init` copies them all out
for editing). A distributed run's bus is signed: with the scenario's [security]
key_file, or else with a fresh key written into the run folder as swarm.key (mode
0600); --insecure leaves it unsigned, and says so.

`campaign` flies the scenario N times in lockstep over worker processes (or a Dask
cluster), row K with --seed K and its drawn keys, and writes campaign.csv, campaign.json
and figures; with [acceptance] pass_rate it exits 0 when the pass rate's 95 % lower
bound clears it, 1 otherwise (docs/campaigns.md).

Several hosts: a `router` runs where every host reaches it; each host runs
`run SCENARIO --only ITS,SYSIDS --zenoh-connect tcp/ROUTER:PORT --start-utc T --bus-key
FILE` with the same scenario, start instant T (UTC, seconds since 1970 or ISO 8601, far
enough ahead for every host to be ready) and key file, and `--zenoh-config FILE` for
TLS or a password between the hosts and the router (`router --zenoh-config`);
`report HOSTDIR... --out MERGED` judges the whole swarm from the hosts' folders.

Watching (docs/watch.md): `watch` serves a page on http://127.0.0.1:PORT/ that draws a
swarm live from its bus (read only: the summary, status and liveliness keys); `run
--watch` serves the same page for the run it flies; `view` plays a finished run from
its tlogs; `report DIR --mcap` writes run.mcap for Foxglove."""
# Over 500 lines: its split, the parser from the commands it runs, waits for the package
# layout of issue 30 (part 4), so that code moves once. (A comment, not the docstring:
# the docstring is --help's text.)
from __future__ import annotations

import argparse
import gc
import re
import shutil
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Callable

from messages.config import ConfigError, parse_sysids
from messages.distribution import bundled_scenarios, copy_configs, resolve_scenario, version

# A start instant sooner than this cannot be met: each host's companions and SITL take
# a few seconds to start (imports, numba's cached kernels), more on a loaded machine.
START_AHEAD_MIN_S = 5.0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formation-swarm", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 2)[2])
    p.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="fly a scenario")
    run.add_argument("config", metavar="SCENARIO",
                     help="scenario TOML (e.g. configs/paper_v5.toml) or a bundled "
                          "scenario's name (e.g. paper_v5)")
    run.add_argument("--lockstep", action="store_true",
                     help="one process, no network, deterministic")
    run.add_argument("--speedup", type=float, default=None,
                     help="distributed mode: x real time (default 1); lockstep: pace the "
                          "run to x real time (default: as fast as it goes)")
    run.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    run.add_argument("--out", help="run folder (default: a new folder under runs/)")
    run.add_argument("--quiet", action="store_true",
                     help="print only the verdict line and the failed criteria")
    run.add_argument("--insecure", action="store_true",
                     help="distributed mode: no swarm key for the run (an unsigned bus: any "
                          "process that reaches it can steer the aircraft); a scenario's "
                          "[security] key_file still signs")
    run.add_argument("--bus-key", metavar="FILE",
                     help="distributed mode: sign the bus with this 32-byte key (the same "
                          "file on every host of a run over several hosts)")
    _override_options(run)
    watch_opts = run.add_argument_group("watching the run in a browser (docs/watch.md)")
    watch_opts.add_argument("--watch", action="store_true",
                            help="serve the live formation page while the run flies")
    watch_opts.add_argument("--watch-port", type=int, default=0, metavar="P",
                            help="its port (default: a free one; the URL is printed)")
    watch_opts.add_argument("--watch-listen", default="127.0.0.1", metavar="ADDR",
                            help="its address (default 127.0.0.1: this machine only)")
    hosts = run.add_argument_group("several hosts (distributed mode)")
    hosts.add_argument("--only", metavar="K,K...",
                       help="fly only these vehicles here (default: all of the scenario)")
    hosts.add_argument("--zenoh-connect", metavar="ENDPOINT",
                       help="the swarm's router (formation-swarm router), e.g. tcp/10.0.0.1:7447")
    hosts.add_argument("--zenoh-config", metavar="FILE",
                       help="with --zenoh-connect: a Zenoh config file (TLS certificates, "
                            "user/password) for the launcher's session and every companion's "
                            "(configs/zenoh/aircraft.json5, docs/security.md)")
    hosts.add_argument("--start-utc", metavar="T",
                       help="the start instant every host is given: UTC as seconds since "
                            "1970 or ISO 8601 (2026-06-01T12:00:00Z)")
    _campaign_parser(sub)
    rtr = sub.add_parser("router", help="the Zenoh router of a swarm over several hosts")
    rtr.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                     help="e.g. tcp/10.0.0.1:7447 (repeatable)")
    rtr.add_argument("--lease", type=float, default=None, metavar="S",
                     help="Zenoh transport lease, s (default the companions' 1 s)")
    rtr.add_argument("--zenoh-config", metavar="FILE",
                     help="a Zenoh config file under --listen: TLS certificates, user/password "
                          "(configs/zenoh/ground_router.json5, docs/security.md)")
    rtr.add_argument("--rx-workers", type=int, default=None, metavar="N",
                     help="Zenoh receive threads: routing goes on while up to N - 1 "
                          "sessions behind one link go silent at once (default 32)")
    rep = sub.add_parser("report", help="redraw figures and metrics from a run folder's logs")
    rep.add_argument("dir", nargs="+",
                     help="a run folder, or the folders of every host of one run")
    rep.add_argument("--out", help="with several folders: merge them into this one")
    rep.add_argument("--mcap", action="store_true",
                     help="also write run.mcap for Foxglove (LocationFix per vehicle, a "
                          "SceneUpdate of aircraft and slots, the formation errors)")
    wat = sub.add_parser("watch", help="draw a flying swarm from its bus in a browser page")
    wat.add_argument("config", metavar="SCENARIO", nargs="?",
                     help="the swarm's scenario (its slots, names and swarm id); without "
                          "it, --swarm and no slots are drawn")
    wat.add_argument("--swarm", metavar="ID", help="swarm id (default: the scenario's)")
    wat.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                     required=True, help="where the swarm's bus is, e.g. tcp/10.0.0.1:7447")
    wat.add_argument("--zenoh-config", metavar="FILE",
                     help="a Zenoh config file under --zenoh-connect: TLS certificates, "
                          "user/password (as the companions')")
    wat.add_argument("--bus-key", metavar="FILE",
                     help="the swarm key: check the states' signatures (without it every "
                          "signed state is drawn as unverified)")
    wat.add_argument("--port", type=int, default=0, help="the page's port (default: a free one)")
    wat.add_argument("--listen", default="127.0.0.1", metavar="ADDR",
                     help="the page's address (default 127.0.0.1: this machine only)")
    vw = sub.add_parser("view", help="replay a finished run from its tlogs in a browser page")
    vw.add_argument("dir", metavar="RUN_DIR")
    vw.add_argument("--port", type=int, default=0, help="the page's port (default: a free one)")
    vw.add_argument("--listen", default="127.0.0.1", metavar="ADDR",
                    help="the page's address (default 127.0.0.1: this machine only)")
    vw.add_argument("--speed", type=float, default=1.0, help="playback x real time (default 1)")
    sub.add_parser("scenarios", help="list the scenarios bundled with the package")
    new = sub.add_parser("new", help="write a scenario file for a formation of any size")
    new.add_argument("name", metavar="NAME", help="the swarm id and, by default, the file NAME.toml")
    new.add_argument("--shape", required=True, help="v, echelon or line")
    new.add_argument("--vehicles", required=True, type=int, metavar="N", help="sysids 1..N, B1 leads")
    new.add_argument("--spacing", required=True, type=float, metavar="M",
                     help="m between a follower and the one ahead in its arm")
    new.add_argument("--mode", default="front",
                     help="front: each follows the one ahead (default); leader: all follow B1")
    new.add_argument("--az-deg", type=float, default=20.0,
                     help="the arms' azimuth from the leader, deg (v, echelon; default 20)")
    new.add_argument("--side", default="right", help="echelon's side: left or right")
    new.add_argument("--firmware", default="px4",
                     help="px4, ardupilot or mixed: every vehicle's SITL personality (mixed: B1 "
                          "and the odd sysids ardupilot)")
    new.add_argument("--gps", default="ideal",
                     help="every vehicle's GNSS class: ideal, rtk or standard (default "
                          "ideal: exact positions, what the guidance alone achieves)")
    new.add_argument("--speed", type=float, default=15.0, help="m/s (default 15)")
    new.add_argument("--alt", type=float, default=100.0, help="m above the origin (default 100)")
    new.add_argument("--start-back", type=float, default=3.0, metavar="M",
                     help="each follower starts this far behind its slot (default 3)")
    new.add_argument("--start-out", type=float, default=2.0, metavar="M",
                     help="... and this far outside it (default 2)")
    new.add_argument("--out", metavar="FILE", help="where to write (default NAME.toml here)")
    new.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    init = sub.add_parser("init", help="copy the bundled configs into a folder, to edit")
    init.add_argument("dir")
    init.add_argument("--force", action="store_true", help="overwrite files already there")
    return p


def _campaign_parser(sub) -> None:
    cam = sub.add_parser("campaign", help="fly a scenario over many seeds and conditions "
                                          "(docs/campaigns.md)")
    cam.add_argument("config", metavar="SCENARIO",
                     help="scenario TOML or a bundled scenario's name, as for run")
    cam.add_argument("--runs", type=int, metavar="N",
                     help="how many runs (default: the scenario's [acceptance] campaign_runs)")
    cam.add_argument("--out", metavar="DIR",
                     help="the campaign's folder (default: a new folder under runs/)")
    cam.add_argument("--jobs", type=int, metavar="J",
                     help="worker processes (default: one a core)")
    cam.add_argument("--vary", action="append", default=[], metavar="KEY=LO:HI",
                     help="draw KEY uniformly in [LO, HI] for each run (repeatable)")
    cam.add_argument("--grid", action="append", default=[], metavar="KEY=A,B,C",
                     help="fly each value of KEY in turn, run k taking cell k mod cells "
                          "of every --grid (repeatable)")
    cam.add_argument("--keep", default="none", choices=("none", "worst", "all"),
                     help="run folders written: none (default), the worst run's re-flown "
                          "into DIR/worst, or every run's into DIR/runs/run_K")
    cam.add_argument("--resume", metavar="DIR",
                     help="carry on the campaign in DIR: fly only the runs not yet in its "
                          "campaign.csv (same scenario and options; --runs may grow)")
    cam.add_argument("--duration", type=float, metavar="S",
                     help="simulated seconds of each run (default: the scenario's)")
    cam.add_argument("--cluster", metavar="ADDRESS",
                     help="fly the runs on this Dask scheduler (e.g. tcp://10.0.0.1:8786; "
                          "the cluster extra)")
    cam.add_argument("--quiet", action="store_true",
                     help="no progress line; print only the summary")
    cam.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="set a scenario key for every run (repeatable), as run --set")
    cam.add_argument("--scatter-m", type=float, metavar="X",
                     help="scatter every vehicle's start by N(0, X^2) m per axis, drawn "
                          "from each run's seed")


def _override_options(p: argparse.ArgumentParser) -> None:
    """--set, --seed, --scatter-m (swarm.scenario.overrides), on run and campaign alike."""
    g = p.add_argument_group("the scenario changed for this run "
                             "(swarm.scenario.overrides, docs/campaigns.md)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a scenario key, e.g. guidance.d_n_m=4 or vehicles.0.gps=rtk "
                        "(repeatable; checked as the file's keys are)")
    g.add_argument("--seed", type=int, metavar="K",
                   help="derive every random process's seed from K (navigation errors, "
                        "turbulence, radio, seeded faults, the start scatter), as a "
                        "campaign's row K does")
    g.add_argument("--scatter-m", type=float, metavar="X",
                   help="move each vehicle's start by N(0, X^2) m per axis, drawn from "
                        "the seed (default 0)")


def _run_dir(out: str | None, name: str) -> Path:
    if out:
        return Path(out)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{name}-{stamp}"
    path, k = base, 1
    while path.exists():
        path, k = Path(f"{base}-{k}"), k + 1
    return path


def _progress(quiet: bool):
    if quiet:
        return None
    def show(line: str) -> None:
        print(line, flush=True)
    return show


def cmd_run(args) -> int:
    from swarm import children
    children.start()     # before any thread of ours; it imports the log writer's modules
    from swarm.report.figures import Painter
    from swarm.report.run_report import SCENARIO_COPY, report, summary
    from swarm.run.progress import Progress
    from swarm.scenario import file as scenario_mod
    from swarm.scenario.overrides import Overrides
    overrides = Overrides.of(args.set, args.seed, args.scatter_m)
    if overrides and not args.lockstep:
        raise ConfigError("--set, --seed, --scatter-m: expected --lockstep (a distributed "
                          "run's processes read the scenario file itself)")
    sc = scenario_mod.load(resolve_scenario(args.config), overrides=overrides)
    sc.companion.signing_key()   # [security] key_file: a bad key is an error before anything starts
    for sysid in sc.sysids:      # [companion] airframe: likewise
        sc.companion.output_for(sysid)
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration {args.duration}: expected > 0 s")
    if args.speedup is not None and not args.speedup > 0:
        raise ConfigError(f"--speedup {args.speedup}: expected > 0")
    speedup = 1.0 if args.speedup is None else args.speedup
    _check_port(args.watch_port, "--watch-port")
    hosting = _hosting(args, sc)
    out = _run_dir(args.out, sc.name)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(sc.path, out / SCENARIO_COPY)
    overrides.write(out)      # the report reads the scenario through them
    _copy_mission(sc, out)
    show = _progress(args.quiet)
    progress = Progress(sc, show) if show else None
    t0 = time.perf_counter()
    page: Any = None           # the watch page (--watch), whichever kind the run has
    painter = Painter()        # started while the run flies: matplotlib's import off its path
    try:
        if args.lockstep:
            from swarm.run.lockstep import run_lockstep
            mode = "lockstep"
            observe = None
            if args.watch:
                from swarm.watch.feeds import LockstepWatch
                page = LockstepWatch(sc, args.watch_listen, args.watch_port, args.speedup)
                observe = page.observe
                print(f"watch: {page.server.url}", flush=True)
            run_lockstep(sc, out, args.duration, progress=progress.lockstep if progress else None,
                         observe=observe,
                         started=lambda: _frozen(painter.start, args.own_process))
        else:
            from swarm.run.distributed import run_distributed
            mode = "distributed"
            keys = _run_keys(sc, out, args.insecure, show, args.bus_key, hosting is not None)
            on_bus = None
            if args.watch:
                from swarm.watch.feeds import LiveWatch
                page = LiveWatch(sc, sc.companion.swarm_id, keys.bus_key, args.watch_listen,
                                 args.watch_port, sc.companion.settings.liveliness_lease_s)
                zcfg = hosting.zenoh_config if hosting is not None else None
                on_bus = lambda ep, utc0: page.attach([ep], utc0, zcfg)   # noqa: E731
                print(f"watch: {page.server.url}", flush=True)
            painter.start()
            pace = run_distributed(sc, out, args.duration, speedup, show=show, keys=keys,
                                   hosting=hosting, on_bus=on_bus)
        m = report(out, mode, pace=None if args.lockstep else pace.as_dict(),
                   extra_failure=None if args.lockstep else pace.failure(),
                   vehicles=hosting.sysids if hosting is not None else sc.sysids, painter=painter)
        if page is not None:
            from swarm.watch.feeds import final_of
            page.server.finish(final_of(m))
    finally:
        painter.close()
        if page is not None:
            page.close()
    wall = time.perf_counter() - t0
    if not args.quiet:
        print(summary(m))
        print(f"{mode} run of {m['duration_s']:.0f} s simulated in {wall:.2f} s wall; "
              f"logs, figures and metrics.json in {out}/")
        if not args.lockstep:
            print(pace.line())
    code = _verdict(m, out if args.quiet else None)
    if not args.lockstep and (advice := pace.advice()) is not None:
        print(advice)            # the last line: what to do about a machine too busy
    return code


def cmd_campaign(args) -> int:
    from swarm.campaign.command import campaign
    return campaign(args)


def _frozen(then: Callable[[], object], own_process: bool) -> None:
    """In a process that is the command's own, what it has made so far (the modules,
    numba's registries, the run's start-up) lives until it exits: moved out of the
    collector's sight (gc.freeze), so that no collection walks it again, nor the one at
    exit (0.1 s of a paper_v5 command). Not in a longer-lived caller's process, where
    it would keep what the caller later drops."""
    if own_process:
        gc.freeze()
    then()


def _verdict(m: dict, out: Path | None = None) -> int:
    """The acceptance line (with the run folder, when nothing else said where it is) and
    each failed criterion; the exit status."""
    where = f" ({out}/)" if out is not None else ""
    print(f"acceptance: {'PASS' if m['passed'] else 'FAIL'}{where}")
    for f in m["failures"]:
        print(f"  - {f}")
    for line in judged_lines(m):
        print(f"  {line}")
    return 0 if m["passed"] else 1


def judged_lines(m: dict) -> list[str]:
    """What the verdict did not judge, said rather than counted as passed; and the
    separation floor when it is the default one (metrics.separation_floor)."""
    lines = []
    if m.get("separation_floor_from", "acceptance.min_separation_m") != "acceptance.min_separation_m":
        lines.append(f"separation judged against {m['separation_floor_m']:g} m "
                     f"({m['separation_floor_from']})")
    if m.get("not_judged_criteria"):
        lines.append("not judged (no limit in [acceptance]): " + ", ".join(m["not_judged_criteria"]))
    return lines


def _copy_mission(sc, out: Path) -> None:
    """The mission file beside the scenario's copy, under the name the scenario gives
    it, so the run folder reads back as it flew (the report loads its scenario.toml)."""
    if sc.mission is None:
        return
    dest = (out / sc.companion.trajectory.mission_file).resolve()
    if out.resolve() in dest.parents:     # a name leading out of the folder stays unwritten
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(sc.companion.mission_file, dest)


def _hosting(args, sc):
    """This host's share of a swarm over several hosts, or None (all vehicles here, on
    a bus of their own). Every flag it needs is checked before anything starts."""
    from swarm.run.ports import Hosting
    given = [f for f, v in (("--only", args.only), ("--zenoh-connect", args.zenoh_connect),
                            ("--start-utc", args.start_utc),
                            ("--zenoh-config", args.zenoh_config)) if v is not None]
    if not given:
        return None
    if args.lockstep:
        raise ConfigError(f"{given[0]}: a run over several hosts is distributed: expected "
                          "no --lockstep")
    for flag, value in (("--zenoh-connect", args.zenoh_connect), ("--start-utc", args.start_utc)):
        if value is None:
            raise ConfigError(f"{given[0]}: a run over several hosts needs {flag} too (the "
                              "router every host reaches, the start instant every host is given)")
    if not re.fullmatch(r"(tcp|tls|quic|udp)/[^/\s]+:\d{1,5}", args.zenoh_connect):
        raise ConfigError(f"--zenoh-connect {args.zenoh_connect}: expected an endpoint like "
                          "tcp/10.0.0.1:7447")
    start = parse_utc(args.start_utc, "--start-utc")
    ahead = start - time.time()
    if ahead < START_AHEAD_MIN_S:
        raise ConfigError(f"--start-utc {args.start_utc}: {ahead:.1f} s from now: expected an "
                          f"instant at least {START_AHEAD_MIN_S:g} s ahead, the same on every "
                          "host, e.g. $(( $(date +%s) + 30 ))")
    sysids = (parse_sysids(args.only, sc.sysids, "--only") if args.only is not None
              else list(sc.sysids))
    if sc.companion.key_file is None and args.bus_key is None and not args.insecure:
        raise ConfigError(f"{given[0]}: the hosts of one run must share a swarm key: expected "
                          "--bus-key FILE (the same file on every host), a scenario "
                          "[security] key_file, or --insecure")
    return Hosting(sysids, args.zenoh_connect, start,
                   zenoh_config_file(args.zenoh_config, "--zenoh-config"))


def zenoh_config_file(path: str | None, flag: str) -> str | None:
    """A Zenoh config file checked now (one line naming it, before anything starts),
    as an absolute path: the companions it is handed to may run elsewhere than here."""
    if path is None:
        return None
    from companion.bus_node import ZenohOptions, zenoh_config
    if not Path(path).is_file():
        raise ConfigError(f"{flag} {path}: no such file (expected a Zenoh JSON5 config)")
    zenoh_config(ZenohOptions(config_file=path), 1.0)     # a ConfigError naming the file
    return str(Path(path).resolve())


def parse_utc(text: str, flag: str) -> float:
    """Seconds since 1970, or an ISO 8601 instant with its zone (Z or +hh:mm)."""
    try:
        value = float(text)
    except ValueError:
        try:
            when = datetime.fromisoformat(text)
        except ValueError:
            when = None
        if when is None or when.tzinfo is None:
            raise ConfigError(f"{flag} {text}: expected UTC as seconds since 1970 or ISO 8601 "
                              "with its zone, e.g. 2026-06-01T12:00:00Z") from None
        value = when.timestamp()
    if not 946684800 <= value <= 4102444800:
        raise ConfigError(f"{flag} {text}: expected an instant between 2000 and 2100")
    return value


def _run_keys(sc, out: Path, insecure: bool, show, bus_key: str | None = None,
              several_hosts: bool = False):
    """The run's keys. An unsigned bus, or an --insecure that was overruled, is said on
    stderr, which --quiet never hides; the signed default is a progress line."""
    from swarm.run.security import run_keys
    if insecure and bus_key is not None:
        raise ConfigError("--insecure and --bus-key: expected one of them")
    keys = run_keys(sc.companion.key_file, sc.companion.key_where, out, insecure,
                    Path(bus_key) if bus_key is not None else None)
    if bus_key is not None and keys.origin == "scenario":
        print("formation-swarm: --bus-key ignored: the scenario's [security] key_file "
              "signs this run", file=sys.stderr)
    if keys.origin == "insecure":
        print(f"formation-swarm: WARNING: bus {keys.describe()}", file=sys.stderr)
    elif insecure:
        print("formation-swarm: --insecure ignored: the scenario's [security] key_file "
              "signs this run", file=sys.stderr)
    if show and keys.origin != "insecure":
        show(f"signing: {keys.describe()}")
    return keys


def _check_port(port: int, flag: str) -> None:
    if not 0 <= port <= 65535:
        raise ConfigError(f"{flag} {port}: expected a TCP port in 0..65535 (0: a free one)")


def _serve_until_stopped(what, url: str) -> int:
    from messages.lifecycle import stop_on_signals
    stop = stop_on_signals()
    print(f"{url}  (Ctrl-C to stop)", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        what.close()
    return 0


def cmd_watch(args) -> int:
    from messages.bus import check_swarm_id
    from swarm.scenario import file as scenario_mod
    from swarm.watch.feeds import LiveWatch
    _check_port(args.port, "--port")
    sc = scenario_mod.load(resolve_scenario(args.config)) if args.config else None
    swarm = args.swarm or (sc.companion.swarm_id if sc is not None else None)
    if swarm is None:
        raise ConfigError("watch: expected a SCENARIO or --swarm ID (which swarm to draw)")
    try:
        check_swarm_id(swarm)
    except ValueError as e:
        raise ConfigError(f"--swarm: {e}") from None
    for ep in args.zenoh_connect:
        if not re.fullmatch(r"(tcp|tls|quic|udp)/[^/\s]+:\d{1,5}", ep):
            raise ConfigError(f"--zenoh-connect {ep}: expected an endpoint like tcp/10.0.0.1:7447")
    key = None
    if args.bus_key is not None:
        from messages.signing import read_key_file
        key = read_key_file(Path(args.bus_key), "--bus-key")
    lease = sc.companion.settings.liveliness_lease_s if sc is not None else 1.0
    # A client's runtimes, as a companion's (one worker, rx handed over to it): Zenoh's
    # default pools woke two rx threads and an app thread for the one link, and the
    # watcher of a 31-vehicle swarm at x1 cost a tenth more (docs/watch.md). Here, not in
    # LiveWatch: a launcher's `run --watch` must not hand its environment to its companions.
    from companion.bus_node import use_zenoh_runtime, zenoh_runtime
    use_zenoh_runtime(zenoh_runtime(1))
    w = LiveWatch(sc, swarm, key, args.listen, args.port, lease)
    try:
        w.attach(args.zenoh_connect, config_file=zenoh_config_file(args.zenoh_config,
                                                                   "--zenoh-config"))
    except Exception:
        w.close()
        raise
    return _serve_until_stopped(w, f"watch: {w.server.url}")


def cmd_view(args) -> int:
    from swarm.watch.feeds import Replay
    _check_port(args.port, "--port")
    d = Path(args.dir)
    if not d.is_dir():
        raise ConfigError(f"{d}: not a run folder")
    if not (d / "scenario.toml").is_file():
        raise ConfigError(f"{d}: no scenario.toml: not a run folder of formation-swarm run")
    if not (0 < args.speed <= 1000):
        raise ConfigError(f"--speed {args.speed}: expected a number in (0, 1000]")
    r = Replay(d, args.listen, args.port, args.speed)
    return _serve_until_stopped(r, f"view: {r.server.url}")


def cmd_router(args) -> int:
    from messages.lifecycle import stop_on_signals
    from swarm.run.router import DEFAULT_LEASE_S, DEFAULT_RX_WORKERS, serve
    stop = stop_on_signals()
    serve(args.listen, DEFAULT_LEASE_S if args.lease is None else args.lease, stop,
          lambda line: print(f"formation-swarm router: {line}", flush=True),
          DEFAULT_RX_WORKERS if args.rx_workers is None else args.rx_workers,
          zenoh_config_file(args.zenoh_config, "--zenoh-config"))
    return 0


def cmd_report(args) -> int:
    from swarm import children
    children.start(children.PRELOAD + ("swarm.report.plots",))   # the figures are drawn at once
    from swarm.report.figures import Painter
    from swarm.report.run_report import merge, report, summary
    dirs = [Path(d) for d in args.dir]
    for d in dirs:
        if not d.is_dir():
            raise ConfigError(f"{d}: not a run folder")
    if len(dirs) > 1 and args.out is None:
        raise ConfigError(f"report {' '.join(args.dir)}: several folders (one run's hosts) "
                          "are merged: expected --out MERGED")
    d = dirs[0] if args.out is None else Path(args.out)
    painter = Painter().start()     # matplotlib (preloaded) while the logs are read
    try:
        m = report(d, painter=painter) if args.out is None else merge(dirs, d, painter)
    finally:
        painter.close()
    print(summary(m))
    if args.mcap:
        from swarm.report.mcap_export import write_mcap
        path = write_mcap(d)
        print(f"Foxglove: {path}")
    print(f"figures and metrics.json rewritten in {d}/; acceptance: "
          f"{'PASS' if m['passed'] else 'FAIL'}")
    for f in m["failures"]:
        print(f"  - {f}")
    return 0 if m["passed"] else 1


def cmd_scenarios(args) -> int:
    found = bundled_scenarios()
    width = max(len(s.name) for s in found)
    for s in found:
        duration = f"{s.duration_s:g} s" if s.duration_s is not None else ""
        print(f"{s.name:<{width}}  {s.vehicles:2d} vehicles  {duration:>6}  {s.summary}")
    print("run one with `formation-swarm run NAME`; `formation-swarm init DIR` copies "
          "them out for editing")
    return 0


def cmd_init(args) -> int:
    dest = Path(args.dir)
    written = copy_configs(dest, args.force)
    print(f"{len(written)} files written under {dest}/; e.g. "
          f"`formation-swarm run {dest / 'paper_v5.toml'}`")
    return 0


def cmd_new(args) -> int:
    from swarm.scenario import file as scenario_mod
    from swarm.scenario.new import scenario_text
    text = scenario_text(args.name, args.shape, args.vehicles, args.spacing, mode=args.mode,
                         az_deg=args.az_deg, side=args.side, firmware=args.firmware,
                         speed_mps=args.speed, alt_m=args.alt, start_back_m=args.start_back,
                         start_out_m=args.start_out, gps=args.gps)
    path = Path(args.out) if args.out else Path(f"{args.name}.toml")
    if path.exists() and not args.force:
        raise ConfigError(f"{path}: already exists: expected a new file (or --force)")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    sc = scenario_mod.load(path)        # what run will read: a file new wrote always loads
    print(f"{path} written: {len(sc.sysids)} vehicles; fly it with "
          f"`formation-swarm run {path} --lockstep`")
    return 0


COMMANDS = {"run": cmd_run, "campaign": cmd_campaign, "watch": cmd_watch, "view": cmd_view,
            "router": cmd_router, "report": cmd_report, "scenarios": cmd_scenarios,
            "init": cmd_init, "new": cmd_new}


def main(argv: list[str] | None = None) -> int:
    """The command line; ``argv`` None: sys.argv, and this process is the command's own
    (the console script, ``python -m swarm.cli``), which it may keep from the collector
    (_frozen). Callers in a longer-lived process pass ``argv``."""
    args = _parser().parse_args(argv)
    args.own_process = argv is None
    try:
        return COMMANDS[args.command](args)
    except ConfigError as e:
        print(f"formation-swarm: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # a child process failed; its log is named in the message
        print(f"formation-swarm: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("formation-swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
