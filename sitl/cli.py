"""formation-sitl: host one or many simulated MAVs as MAVLink vehicles in one process.

    formation-sitl --scenario configs/<file>.toml [--only 1,2] [--speedup X] [--log-dir DIR]
                   [--utc-start UNIX_S] [--start-at UNIX_S]
    formation-sitl --sysid K [--lat --lon --alt --heading --speed] [--speedup X]
    formation-sitl --sysid K --on-ground [--lat --lon --home-alt --heading]

Vehicle sysid K streams to its companion on 127.0.0.1:(14540 + K - 1) and to a ground
station on 127.0.0.1:14550 (PX4 SITL's ports) and answers on the socket it sends from.
A bad option or config prints one line and exits 2; SIGINT/SIGTERM end the run cleanly
(logs flushed, summary printed); the process also ends when its parent dies.
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from messages.config import ConfigError
from messages.distribution import resolve_scenario, version
from messages.lifecycle import PACING_FILE, die_with_parent, stop_on_signals
from sitl.host import StartMissed


def _parser() -> argparse.ArgumentParser:
    from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
    from sitl.nav_errors import GNSS_CLASSES
    from sitl.scenario_file import DEFAULT_ORIGIN
    from sitl.vehicle_logic import FIRMWARES, PX4
    from sitl.wind import TURBULENCE

    p = argparse.ArgumentParser(prog="formation-sitl", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--scenario", metavar="TOML",
                      help="every vehicle of a scenario (a file, or a bundled scenario's name)")
    what.add_argument("--sysid", type=int, metavar="K", help="one vehicle with this sysid")
    p.add_argument("--only", metavar="K,K...",
                   help="with --scenario: only these vehicles (the rest fly on other hosts)")
    one = p.add_argument_group("one vehicle (--sysid)")
    one.add_argument("--lat", type=float, default=DEFAULT_ORIGIN.lat_deg, help="home latitude, deg")
    one.add_argument("--lon", type=float, default=DEFAULT_ORIGIN.lon_deg, help="home longitude, deg")
    one.add_argument("--home-alt", type=float, default=DEFAULT_ORIGIN.alt_amsl_m,
                     help="home altitude AMSL, m (default %(default)s)")
    one.add_argument("--alt", type=float, default=100.0, help="start height above home, m")
    one.add_argument("--heading", type=float, default=0.0, help="start heading, deg from north")
    one.add_argument("--speed", type=float, default=15.0, help="start airspeed, m/s")
    one.add_argument("--disarmed", action="store_true",
                     help="start disarmed (gliding, no thrust) instead of armed")
    p.add_argument("--on-ground", action="store_true",
                   help="start every vehicle at rest on the ground at its home, disarmed, "
                        "facing --heading (a scenario: its heading_deg); --alt and --speed "
                        "do not apply")
    net = p.add_argument_group("links")
    net.add_argument("--companion-host", default="127.0.0.1")
    net.add_argument("--companion-port", type=int, help="one vehicle: its companion's port")
    net.add_argument("--companion-port-base", type=int, metavar="B",
                     help="sysid K streams to B + K - 1 (default 14540)")
    net.add_argument("--gcs-host", default="127.0.0.1")
    net.add_argument("--gcs-port", type=int, help="ground station port (default 14550)")
    net.add_argument("--signing-key", metavar="FILE",
                     help="32-byte MAVLink 2 signing key: sign all, refuse unsigned")
    run = p.add_argument_group("run")
    run.add_argument("--speedup", type=float, default=1.0, help="x real time (default 1)")
    run.add_argument("--duration", type=float, help="stop after this many simulated seconds")
    run.add_argument("--log-dir", metavar="DIR", help="write vehicle_<sysid>.tlog files here, "
                     "and the pacing figures (sitl_pacing.json) at the end")
    run.add_argument("--setpoint-timeout", type=float, default=None,
                     help="COM_OF_LOSS_T, s (default 0.5)")
    run.add_argument("--firmware", choices=FIRMWARES, default=PX4,
                     help="personality of vehicles whose scenario entry names none: PX4 "
                          "(OFFBOARD) or ArduPlane (GUIDED, its mode numbers); default px4")
    run.add_argument("--shared-frame", action="store_true",
                     help="old bench view: every LOCAL_POSITION_NED about the scenario origin "
                          "and every time_boot_ms from the run's start (default: each "
                          "vehicle its own start point and boot clock, as real aircraft)")
    run.add_argument("--utc-start", type=float, metavar="UNIX_S",
                     help="simulated UTC at the start, s since 1970 (default: now); "
                          "SYSTEM_TIME then runs with simulated time")
    run.add_argument("--start-at", type=float, metavar="UNIX_S",
                     help="wait until the wall clock (UTC) reads this, then step from "
                          "simulated t = 0 paced from that instant, so SITLs on several "
                          "hosts given the same instant run in step (sets --utc-start too, "
                          "unless given); fails if the instant passed before it was ready")
    fld = p.add_argument_group("field conditions (docs/sitl.md)")
    fld.add_argument("--gps", choices=GNSS_CLASSES, metavar="CLASS",
                     help="every vehicle's GNSS class: ideal, rtk or standard (default: the "
                          "scenario's [navigation] gps, else standard)")
    fld.add_argument("--wind", metavar="SPEED@FROM",
                     help="steady wind, m/s from a direction in deg (e.g. 5@90: 5 m/s from the east)")
    fld.add_argument("--turbulence", choices=TURBULENCE, metavar="LEVEL",
                     help="Dryden turbulence: none, light, moderate or severe")
    fld.add_argument("--seed", type=int, metavar="N",
                     help="seed of every random process (default: the scenario's, else 0); "
                          "written to field.json in --log-dir")
    run.add_argument("--airframe", default=str(DEFAULT_AIRFRAME))
    run.add_argument("--autopilot", default=str(DEFAULT_AUTOPILOT))
    run.add_argument("--quiet", action="store_true", help="no start-up and summary lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="formation-sitl: %(message)s")
    try:
        return _run(args)
    except ConfigError as e:
        print(f"formation-sitl: {e}", file=sys.stderr)
        return 2
    except StartMissed as e:
        print(f"formation-sitl: {e}", file=sys.stderr)
        return 1


def _run(args) -> int:
    from messages.mavlink_profile import SETPOINT_TIMEOUT_DEFAULT_S
    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot
    from sitl.launch import LinkOptions, build_host, read_signing_key
    from sitl.params import SETPOINT_TIMEOUT_RANGE_S
    from sitl.scenario_file import load_scenario, only_vehicles, single_vehicle

    if not args.speedup > 0 or args.speedup > 1000:
        raise ConfigError(f"--speedup {args.speedup}: expected 0 < X <= 1000")
    timeout = SETPOINT_TIMEOUT_DEFAULT_S if args.setpoint_timeout is None else args.setpoint_timeout
    lo, hi = SETPOINT_TIMEOUT_RANGE_S
    if not lo <= timeout <= hi:
        raise ConfigError(f"--setpoint-timeout {timeout}: expected {lo}..{hi} s")
    for name in ("companion_port", "companion_port_base", "gcs_port"):
        port = getattr(args, name)
        if port is not None and not 1 <= port <= 65535:
            raise ConfigError(f"--{name.replace('_', '-')} {port}: expected 1..65535")
    if args.scenario:
        spec = load_scenario(resolve_scenario(args.scenario))
        if args.only is not None:
            spec.vehicles = only_vehicles(spec, args.only)
    elif args.only is not None:
        raise ConfigError(f"--only {args.only}: applies to --scenario only")
    else:
        spec = single_vehicle(args.sysid, args.lat, args.lon, args.home_alt, args.alt,
                              args.heading, args.speed)
        spec.vehicles[0].armed = not args.disarmed
    if args.on_ground:
        for v in spec.vehicles:
            v.put_on_ground()
    spec.shared_frame = args.shared_frame
    _field_options(spec.field, args)
    for flag, value in (("--utc-start", args.utc_start), ("--start-at", args.start_at)):
        if value is not None and not 946684800 <= value <= 4102444800:
            raise ConfigError(f"{flag} {value}: expected seconds since 1970 between 2000 "
                              "and 2100")
    utc_start = args.utc_start if args.utc_start is not None else args.start_at
    key = read_signing_key(args.signing_key) if args.signing_key else None
    airframe, autopilot = load_airframe(args.airframe), load_autopilot(args.autopilot)

    stop = stop_on_signals()
    orphaned = die_with_parent()
    host = build_host(spec, airframe, autopilot, speedup=args.speedup,
                      links=LinkOptions(args.companion_host, args.gcs_host, args.companion_port,
                                        args.companion_port_base, args.gcs_port),
                      signing_key=key, log_dir=args.log_dir, setpoint_timeout_s=timeout,
                      stop=stop, watchdog=orphaned, firmware=args.firmware,
                      utc_start_s=utc_start)
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    for ep in host.endpoints:
        c, g = (link.cfg.remote for link in ep.links)
        say(f"formation-sitl: sysid {ep.sysid}: companion {c[0]}:{c[1]} "
            f"(from :{ep.local_port('companion')}), gcs {g[0]}:{g[1]} "
            f"(from :{ep.local_port('gcs')}){', signed' if key else ''}")
    say(f"formation-sitl: {len(host.endpoints)} vehicle(s) at {args.speedup:g}x real time")
    if args.start_at is not None:
        say(f"formation-sitl: waiting for the start instant {args.start_at:.3f} "
            f"({args.start_at - time.time():.1f} s from now)")
    try:
        stats = host.run(args.duration, start_at_utc_s=args.start_at)
    finally:
        host.close()
    say(f"formation-sitl: {stats.summary(host.fleet.time_s, host.wall_s)}")
    if args.log_dir:
        # For the launcher, which judges whether the simulation kept its pace.
        (Path(args.log_dir) / PACING_FILE).write_text(
            json.dumps(stats.as_dict(host.fleet.time_s, host.wall_s), indent=1) + "\n")
    for ep in host.endpoints:
        bad = {k: v for k, v in sorted(ep.counters.items())
               if k.startswith("rx_") and k not in ("rx_datagrams", "rx_msgs") or "refused" in k}
        if bad:
            say(f"formation-sitl: sysid {ep.sysid} refused/dropped: {bad}")
    return 0


def _field_options(field, args) -> None:
    """--gps, --wind, --turbulence, --seed over the scenario's field conditions."""
    from sitl.field import parse_wind
    if args.gps is not None:
        field.gps, field.vehicle_gps = args.gps, {}
    if args.wind is not None:
        field.wind_speed_mps, field.wind_from_deg = parse_wind(args.wind)
    if args.turbulence is not None:
        field.turbulence = args.turbulence
    if args.seed is not None:
        if not 0 <= args.seed < 2 ** 63:
            raise ConfigError(f"--seed {args.seed}: expected 0..2^63-1")
        field.seed = args.seed


if __name__ == "__main__":
    sys.exit(main())
