"""formation-companion: the outer loop of one vehicle (paper section 2).

    formation-companion --sysid K --config FILE [--mavlink URL] [--zenoh-config FILE]
                        [--zenoh-listen EP]... [--zenoh-connect EP]... [--no-multicast]
                        [--signing-key FILE | --bus-key FILE]

Reads vehicle K's state from its autopilot over MAVLink, publishes it on the Zenoh bus,
reads its leader's and neighbours' states from the bus, and flies the formation by
sending acceleration setpoints; it switches the vehicle to OFFBOARD once its setpoint
stream runs. With a swarm key (the scenario's [security] key_file, or --signing-key)
the autopilot link is MAVLink 2 signed and bus states are signed and checked (with
--bus-key, the bus states only). Without a key it warns, once, at start: any process
that reaches the bus can steer this aircraft. A bad option or config prints one line
and exits 2; SIGINT/SIGTERM (or the death of the parent process) end it cleanly, with
the Zenoh session closed.
"""
from __future__ import annotations

import argparse
import sys

from messages.config import ConfigError
from messages.distribution import resolve_scenario, version
from messages.lifecycle import LoopWatchdog, die_with_parent, stop_on_signals

PRINT_INTERVAL_S = 5.0
# Whole seconds (signal.alarm). A turn of the loop takes well under a millisecond and
# the vehicle leaves OFFBOARD after 0.5 s without a setpoint, so a loop that has not
# come back for 3 s is hung, not slow.
LOOP_WATCHDOG_S = 3
CLOSE_DEADLINE_S = 2
UNSIGNED_WARNING = ("WARNING: the bus is unsigned, so any process that reaches it can steer "
                    "this aircraft with a forged leader state; name a 32-byte swarm key in "
                    "the scenario ([security] key_file) or pass --signing-key FILE")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="formation-companion", description=__doc__.split("\n\n")[2],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    p.add_argument("--sysid", type=int, required=True, metavar="K",
                   help="this vehicle's MAVLink system id (a vehicle of the scenario)")
    p.add_argument("--config", required=True, metavar="TOML",
                   help="scenario file ([swarm], [[vehicles]], [guidance], [companion], ...), "
                        "or a bundled scenario's name")
    p.add_argument("--mavlink", metavar="URL",
                   help="autopilot link: udpin:HOST:PORT (listen; answer the vehicle where "
                        "it sends from), udpout:HOST:PORT (send to it) or "
                        "serial:DEVICE:BAUD (a UART, e.g. serial:/dev/ttyAMA0:921600). Default "
                        "udpin:127.0.0.1:<14540+K-1>, PX4 SITL's offboard port; listening "
                        "on 127.0.0.1 only, so nothing off this machine can command the "
                        "vehicle (use udpin:0.0.0.0:PORT to accept a remote autopilot)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="32-byte swarm key (overrides the scenario's [security] key_file): "
                        "sign the autopilot link and the bus states, refuse unsigned ones")
    p.add_argument("--bus-key", metavar="FILE",
                   help="32-byte swarm key for the bus states only, the autopilot link "
                        "unsigned (overrides [security] key_file; formation-swarm run "
                        "passes the key it made for the run)")
    p.add_argument("--mute-unread-streams", action="store_true",
                   help="ask the autopilot to stop the streams the companion does not read "
                        "(SET_MESSAGE_INTERVAL -1), so it wakes ~50 times a second instead "
                        "of ~270: only on a link that serves the companion alone")
    z = p.add_argument_group("bus (Zenoh; peer mode, multicast scouting on, by default)")
    z.add_argument("--zenoh-config", metavar="JSON5", help="a Zenoh config file "
                   "(routers, TLS, ...); the options below override it")
    z.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="listen on e.g. tcp/127.0.0.1:7447 (repeatable)")
    z.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="connect to e.g. tcp/127.0.0.1:7447 (repeatable)")
    z.add_argument("--no-multicast", action="store_true",
                   help="no multicast scouting: only the endpoints given (tests, isolation)")
    z.add_argument("--zenoh-mode", choices=("peer", "client"),
                   help="default peer (or the config file's)")
    p.add_argument("--quiet", action="store_true",
                   help=f"no status line on stderr every {PRINT_INTERVAL_S:g} s")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    name = f"formation-companion[{args.sysid}]"
    try:
        return _run(args, lambda text: print(f"{name}: {text}", file=sys.stderr, flush=True))
    except ConfigError as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 2


def _run(args, say) -> int:
    from companion.bus_node import BusNode, ZenohOptions, use_companion_runtime, zenoh_config
    from companion.link import AutopilotLink, parse_mavlink_url
    from companion.node import node_class
    from companion.scenario import load_companion_scenario
    from messages.mavlink_profile import companion_port
    from messages.signing import BusSigner, read_key_file

    scenario = load_companion_scenario(resolve_scenario(args.config))
    controller = scenario.controller(args.sysid)         # ConfigError if not in the scenario
    settings = scenario.settings
    link_key, bus_key = _keys(args, scenario, read_key_file)
    url = parse_mavlink_url(args.mavlink or f"udpin:127.0.0.1:{companion_port(args.sysid)}")
    zcfg = zenoh_config(ZenohOptions(args.zenoh_config, args.zenoh_listen, args.zenoh_connect,
                                     False if args.no_multicast else None, args.zenoh_mode),
                        settings.liveliness_lease_s)

    stop = stop_on_signals()
    orphaned = die_with_parent()
    if bus_key is None:                # a warning, not a status line: --quiet keeps it
        say(UNSIGNED_WARNING)
    link = AutopilotLink(url, args.sysid, settings.link_timeout_s, scenario.origin,
                         signing_key=link_key)
    use_companion_runtime(zcfg, len(scenario.graph.sysids))
    watchdog = LoopWatchdog(LOOP_WATCHDOG_S)

    def should_stop() -> bool:
        watchdog.kick()                # once a turn: a hung turn ends the process
        return stop.is_set() or orphaned()

    try:
        bus = BusNode(zcfg, scenario.swarm_id, args.sysid,
                      BusSigner(bus_key) if bus_key is not None else None, radio=scenario.radio)
        try:
            node = node_class(scenario, args.sysid)(link, bus, controller, settings, scenario.swarm_id, say,
                        0.0 if args.quiet else PRINT_INTERVAL_S,
                        output=scenario.output_for(args.sysid),
                        mute_unread_streams=args.mute_unread_streams,
                        sortie=scenario.sortie_gate(args.sysid))
            if not args.quiet:
                steering = ("flown by its own autopilot: nothing sent to it"
                            if scenario.flown_by_autopilot(args.sysid)
                            else f"output {node.output.setting}, guidance at "
                                 f"{settings.rate_hz:g} Hz")
                say(f"{controller.node.name} on swarm {scenario.swarm_id!r}, autopilot {url}, "
                    f"{steering}, state at {settings.state_rate_hz:g} Hz, "
                    f"{_signing_words(link_key, bus_key)}{_radio_words(scenario.radio)}")
            node.run(should_stop)
            if not args.quiet:
                say(f"stopping: {node.status_line()}")
                say(node.latency_summary())
        finally:
            # Leave even if the Zenoh session does not close: nothing of ours is
            # unwritten by now, and a dead launcher's children must go.
            watchdog.deadline(CLOSE_DEADLINE_S)
            bus.close()
    finally:
        link.close()
    return 0


def _keys(args, scenario, read_key_file) -> tuple[bytes | None, bytes | None]:
    """(autopilot link key, bus key): an option wins over the scenario's key_file."""
    if args.bus_key and args.signing_key:
        raise ConfigError("--bus-key and --signing-key: expected one of them (--signing-key "
                          "signs the autopilot link too)")
    if args.bus_key:
        return None, read_key_file(args.bus_key, "--bus-key")
    key = (read_key_file(args.signing_key, "--signing-key") if args.signing_key
           else scenario.signing_key())
    return key, key


def _radio_words(radio) -> str:
    if radio is None:
        return ""
    return (f", radio {radio.kind} (drop {100 * radio.drop:g} %, {1e3 * radio.latency_s:g} "
            f"+- {1e3 * radio.jitter_s:g} ms, {radio.bandwidth_Bps:.0f} B/s, seed {radio.seed})")


def _signing_words(link_key: bytes | None, bus_key: bytes | None) -> str:
    if link_key is not None:
        return "signed"
    return "bus signed, autopilot link unsigned" if bus_key is not None else "UNSIGNED"


if __name__ == "__main__":
    sys.exit(main())
