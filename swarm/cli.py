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
# The parser and the entry point; what each command does is swarm.commands. (A comment,
# not the docstring: the docstring is --help's text.)
from __future__ import annotations

import argparse
import sys

from messages.config import ConfigError
from messages.distribution import version
from swarm.commands import COMMANDS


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
    run.add_argument("--no-figures", action="store_true",
                     help="logs and metrics.json only, no figures (formation-swarm report "
                          "RUN_DIR draws them later)")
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
