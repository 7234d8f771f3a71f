"""The I/O-only floor of a companion: the same sockets and messages, no work on them.

    python -m bench.companion_floor --sysid K --swarm ID --mavlink udpin:HOST:PORT \
                                    --zenoh-listen ENDPOINT

What a companion cannot avoid paying, measured so that its own cost can be read against
it (bench.companion_loop runs both, side by side): it waits on its autopilot socket,
reads every datagram, and for each GLOBAL_POSITION_INT (found by its message id in the
MAVLink 2 header, not decoded) sends one ready-made SET_POSITION_TARGET_LOCAL_NED and
publishes one ready-made state on the bus; it takes every bus sample out of the same
kind of ring channel, with the same Zenoh runtime and the same subscriptions
(companion.bus_node), and copies its payload out, as a decoder must. A HEARTBEAT goes out
once a second. No parsing, no guidance, no encoding: the rest of the companion's CPU is
its own.
"""
from __future__ import annotations

import argparse
import select
import signal
import socket
import sys
import time

from pymavlink.dialects.v20 import common as mav

from companion.bus_node import BusNode, ZenohOptions, use_one_zenoh_worker, zenoh_config
from messages.bus import VehicleState, encode_state
from messages.mavlink_profile import COMPANION_COMPID

_GPI = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
_LEASE_S = 1.0


def _msgid(frame: bytes) -> int | None:
    """The message id of a MAVLink 2 frame at the start of ``frame``."""
    if len(frame) < 10 or frame[0] != mav.PROTOCOL_MARKER_V2:
        return None
    return frame[7] | frame[8] << 8 | frame[9] << 16


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.companion_floor",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--sysid", type=int, required=True)
    p.add_argument("--swarm", required=True)
    p.add_argument("--mavlink", required=True, metavar="udpin:HOST:PORT")
    p.add_argument("--zenoh-listen", required=True, metavar="ENDPOINT")
    a = p.parse_args(argv)
    _, host, port = a.mavlink.split(":")
    use_one_zenoh_worker()
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))

    out = mav.MAVLink(None, a.sysid, COMPANION_COMPID)
    setpoint = mav.MAVLink_set_position_target_local_ned_message(
        0, a.sysid, 1, mav.MAV_FRAME_LOCAL_NED, 0b0000110000111111, 0, 0, 0, 0, 0, 0,
        0.1, 0.2, 0.3, 0, 0).pack(out)
    heartbeat = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                              mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(out)
    state = encode_state(VehicleState(a.sysid, 1, 1_767_225_600.0, (0.0, 0.0, -100.0),
                                      (15.0, 0.0, 0.0), 47.4, 8.5, 100.0), a.swarm)
    bus = BusNode(zenoh_config(ZenohOptions(listen=[a.zenoh_listen], multicast=False), _LEASE_S),
                  a.swarm, a.sysid)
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
                if _msgid(data) == _GPI:
                    sock.sendto(setpoint, peer)
                    bus._state_pub.put(state)          # the publisher the companion uses
            while (sample := bus._states.try_recv()) is not None:
                sample.payload.to_bytes()
            while bus._alive.try_recv() is not None:
                pass
            if peer is not None and time.monotonic() >= next_hb:
                next_hb += 1.0
                sock.sendto(heartbeat, peer)
    finally:
        bus.close()
        sock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
