"""What each formation-swarm command does, given its parsed arguments (swarm.cli parses them)."""
from __future__ import annotations

import gc
import re
import shutil
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Callable

from messages.config import ConfigError, parse_sysids
from messages.distribution import bundled_scenarios, copy_configs, resolve_scenario

# A start instant sooner than this cannot be met: each host's companions and SITL take
# a few seconds to start (imports, numba's cached kernels), more on a loaded machine.
START_AHEAD_MIN_S = 5.0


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
    longest = scenario_mod.MAX_DURATION_S
    if args.duration is not None and not 0 < args.duration <= longest:
        raise ConfigError(f"--duration {args.duration}: expected > 0 s and <= {longest:g} s")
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
    # Started while the run flies: matplotlib's import off its path.
    painter = None if args.no_figures else Painter()
    start_painter = painter.start if painter is not None else lambda: None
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
                         started=lambda: _frozen(start_painter, args.own_process))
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
            start_painter()
            pace = run_distributed(sc, out, args.duration, speedup, show=show, keys=keys,
                                   hosting=hosting, on_bus=on_bus)
        m = report(out, mode, pace=None if args.lockstep else pace.as_dict(),
                   extra_failure=None if args.lockstep else pace.failure(),
                   vehicles=hosting.sysids if hosting is not None else sc.sysids, painter=painter,
                   figures=not args.no_figures)
        if page is not None:
            from swarm.watch.feeds import final_of
            page.server.finish(final_of(m))
    finally:
        if painter is not None:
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
    """The mission files beside the scenario's copy (the main leader's, and a sortie's
    followers'), under the names the scenario gives them, so the run folder reads back
    as it flew (the report loads its scenario.toml)."""
    files = [] if sc.mission is None else [(sc.companion.trajectory.mission_file,
                                            sc.companion.mission_file)]
    files += [(g.mission_file, g.mission.path) for g in sc.sortie.vehicles.values()
              if g.mission is not None and g.mission_file is not None]
    for name, source in files:
        dest = (out / name).resolve()
        if out.resolve() in dest.parents:     # a name leading out of the folder stays unwritten
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, dest)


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
