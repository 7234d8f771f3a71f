"""The I/O-only floor of a companion: the same sockets and messages, no work on them.

    python -m bench.companion_floor --sysid K --config TOML --mavlink udpin:HOST:PORT \
                                    --zenoh-listen ENDPOINT

What a companion cannot avoid paying, measured so that its own cost can be read against
it (bench.companion_loop runs both, side by side): it waits on its autopilot socket,
reads every datagram, and for each GLOBAL_POSITION_INT (found by its message id in the
MAVLink 2 header, not decoded) sends one ready-made SET_POSITION_TARGET_LOCAL_NED, and
publishes one ready-made state at the scenario's state rate on its cell's key. It
subscribes to what the companion would (companion.interest: its leader chain and the
cells around it, placed at the state rate and re-declared as it crosses cells, each in
a ring channel with the same Zenoh runtime as companion.bus_node) and copies every
payload out, as a decoder must, counting them: it takes in as many states as the
companion does, or it is no floor. A HEARTBEAT goes out once a second. No parsing,
no guidance, no encoding: the rest of the companion's CPU is its own.
"""
from __future__ import annotations

import argparse
import select
import signal
import socket
import struct
import sys
import time

import zenoh
from pymavlink.dialects.v20 import common as mav

from companion.bus_node import (
    ALIVE_RING,
    STATE_RING,
    ZenohOptions,
    use_companion_runtime,
    zenoh_config,
)
from companion.interest import Interest, StateGate
from companion.scenario import load_companion_scenario
from messages.bus import (
    VehicleState,
    alive_key,
    all_alive_selector,
    cell_states_selector,
    encode_state,
    state_key,
    vehicle_states_selector,
)
from messages.frames import geodetic_to_ned
from messages.mavlink_profile import COMPANION_COMPID

_GPI = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
_GPI_FIELDS = struct.Struct("<Iiii")            # time_boot_ms, lat, lon, alt (wire order)


def _msgid(frame: bytes) -> int | None:
    """The message id of a MAVLink 2 frame at the start of ``frame``."""
    if len(frame) < 10 or frame[0] != mav.PROTOCOL_MARKER_V2:
        return None
    return frame[7] | frame[8] << 8 | frame[9] << 16


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.companion_floor",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--sysid", type=int, required=True)
    p.add_argument("--config", required=True, metavar="TOML")
    p.add_argument("--mavlink", required=True, metavar="udpin:HOST:PORT")
    p.add_argument("--zenoh-listen", required=True, metavar="ENDPOINT")
    a = p.parse_args(argv)
    _, host, port = a.mavlink.split(":")
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))

    sc = load_companion_scenario(a.config)
    s, params = sc.settings, sc.params
    interest = Interest.for_vehicle(sc.graph, a.sysid, params.d_n_m, s.speed_max_mps,
                                    s.state_rate_hz, params.leader_weight)
    gate = StateGate(s.state_rate_hz, 1.0 / s.rate_hz)
    out = mav.MAVLink(None, a.sysid, COMPANION_COMPID)
    setpoint = mav.MAVLink_set_position_target_local_ned_message(
        0, a.sysid, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000110000111111, 0, 0, 0, 0, 0, 0,
        0.1, 0.2, 0.3, 0, 0).pack(out)
    heartbeat = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                              mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(out)
    state = encode_state(VehicleState(a.sysid, 1, 1_767_225_600.0, (0.0, 0.0, -100.0),
                                      (15.0, 0.0, 0.0), 47.4, 8.5, 100.0), sc.swarm_id)
    cfg = zenoh_config(ZenohOptions(listen=[a.zenoh_listen], multicast=False), s.liveliness_lease_s)
    use_companion_runtime(cfg, len(sc.graph.sysids))
    session = zenoh.open(cfg)
    token = session.liveliness().declare_token(alive_key(sc.swarm_id, a.sysid))
    alive = session.liveliness().declare_subscriber(
        all_alive_selector(sc.swarm_id), zenoh.handlers.RingChannel(ALIVE_RING), history=True)
    subs: dict[str, zenoh.Subscriber] = {}
    pub, pub_cell, listened = None, None, None
    received = 0
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, int(port)))
    sock.setblocking(False)
    peer = None
    next_hb = time.monotonic()
    try:
        while not stop:
            try:
                select.select([sock], [], [], 0.05)
            except InterruptedError:
                continue
            while True:
                try:
                    data, peer = sock.recvfrom(2048)
                except BlockingIOError:
                    break
                if _msgid(data) != _GPI:
                    continue
                sock.sendto(setpoint, peer)
                boot_ms, lat, lon, alt = _GPI_FIELDS.unpack_from(data, 10)
                if gate.due(boot_ms / 1000.0):
                    # Follow the interest as the companion does (it moves at the
                    # bench's 15 m/s, so its block changes every second or so): the
                    # same cells listened to, so the same states sent to us.
                    interest.update(geodetic_to_ned(lat * 1e-7, lon * 1e-7, alt * 1e-3,
                                                    sc.origin.lat_deg, sc.origin.lon_deg,
                                                    sc.origin.alt_m), None)
                    assert interest.cell is not None
                    if interest.cell != pub_cell:
                        if pub is not None:
                            pub.undeclare()
                        pub_cell = interest.cell
                        pub = session.declare_publisher(
                            state_key(sc.swarm_id, a.sysid, pub_cell),
                            congestion_control=zenoh.CongestionControl.DROP,
                            priority=zenoh.Priority.REAL_TIME, express=True)
                    if interest.cells is not listened:
                        listened = interest.cells
                        exprs = ({vehicle_states_selector(sc.swarm_id, k) for k in interest.sysids}
                                 | {cell_states_selector(sc.swarm_id, c) for c in listened})
                        for e in exprs - subs.keys():      # the new ones before the old go
                            subs[e] = session.declare_subscriber(
                                e, zenoh.handlers.RingChannel(STATE_RING),
                                allowed_origin=zenoh.Locality.REMOTE)
                        for e in subs.keys() - exprs:
                            sub = subs.pop(e)
                            while sub.try_recv() is not None:
                                received += 1
                            sub.undeclare()
                    assert pub is not None
                    pub.put(state)
            for sub in subs.values():
                while (sample := sub.try_recv()) is not None:
                    sample.payload.to_bytes()
                    received += 1
            while alive.try_recv() is not None:
                pass
            if peer is not None and time.monotonic() >= next_hb:
                next_hb += 1.0
                sock.sendto(heartbeat, peer)
    finally:
        print(f"floor: {received} states received", file=sys.stderr)
        things: list = [*subs.values(), alive, token] + ([pub] if pub is not None else [])
        for thing in things:
            thing.undeclare()
        session.close()
        sock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
