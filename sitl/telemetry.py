"""Every vehicle's streams of one host, each tick, at once: which are due, their fields
(sitl.telemetry_rows) and their frames (sitl.mavlink_pack), then one sendto a datagram.

The schedule is two (links x streams) arrays, interval and next due time, in
simulated seconds; each ``Link`` holds a row of each (views: SET_MESSAGE_INTERVAL
writes there). A stream falls due when now reaches its next due time; it is then due
again an interval later (or now, if it fell behind). The fleet's arrays are read and
cleaned once a tick; each stream's fields are made for the vehicles it is due on,
all of them in one call, and packed with each link's own seq and, on a signed link,
its signature. A link's frames of one tick go out in as few datagrams as fit
STREAM_DATAGRAM_BYTES, as PX4 sends what one iteration of its MAVLink loop produced
in one UDP packet: a receiver wakes once a tick, not once a message.

The per-vehicle Python work left is one sendto a datagram, and on a signed link one
hashlib call a frame. Each link's seq lives in one array here (the endpoint's other
messages read and advance it there too); a signed link's timestamp stays in its
pymavlink object, whose parser moves it on as signed frames arrive.
"""
from __future__ import annotations

import functools
import math
from typing import cast

import numpy as np
from pymavlink.dialects.v20 import common as mav

from messages.mavlink_profile import AUTOPILOT_COMPID
from messages.signing import keep_near_wall_clock
from sitl import mavlink_pack
from sitl.telemetry_rows import (
    FIELDS,
    GNSS_COLUMNS,
    ONLY_FOR,
    Rows,
    finite_rows,
    taken,
    unit_quaternions,
)

STREAM_DATAGRAM_BYTES = 1472   # one Ethernet MTU of UDP payload, PX4's network buffer
STREAM_IDS = list(FIELDS)      # the schedule's columns, in sending order
COLUMN = {m: k for k, m in enumerate(STREAM_IDS)}


def new_schedule_row() -> tuple[np.ndarray, np.ndarray]:
    """A link's (interval, next due) rows, before a host stacks them."""
    return np.zeros(len(STREAM_IDS)), np.zeros(len(STREAM_IDS))


class FleetRows:
    """Every vehicle's ``Rows`` (sitl.telemetry_rows) now, each array read from the fleet
    and cleaned when a stream first reads it: the estimate in place of the plant's
    position where sitl.field models one, the truth beside it. ``gnss_now_s``: the
    time a fix's age is counted to (default: the fleet's, in whole microseconds)."""

    def __init__(self, fleet, cmd, epoch_us: int, homes, local_origins, boot_offsets_us,
                 sysids, autopilots, field=None, gnss_now_s: float | None = None):
        self._fleet, self._cmd, self._field = fleet, cmd, field
        t = float(fleet.time_s)
        self.sim_us = int(round(t * 1e6)) if math.isfinite(t) else 0
        self.n = n = len(sysids)
        self._gnss_now_s = gnss_now_s
        self.sysid = np.asarray(sysids, np.int64)
        self.boot_ms = ((self.sim_us + np.asarray(boot_offsets_us, np.int64)) // 1000) & 0xFFFFFFFF
        self.unix_us = np.full(n, epoch_us + self.sim_us, np.int64)
        self.home = np.asarray(homes, float).reshape(n, 3)
        self.local_origin = np.asarray(local_origins, float).reshape(n, 3)
        self.autopilot = np.asarray(autopilots, np.int64)
        self.custom_mode = self.rx_errors = self.rx_total = np.zeros(n, np.int64)
        self._geo = None

    def _clean(self, a, width: int = 0) -> np.ndarray:
        a = finite_rows(a)
        return a.reshape(self.n, width) if width else a.reshape(self.n)

    @property
    def _modelled(self) -> bool:
        return self._field is not None and self._field.modelled

    @functools.cached_property
    def true_pos(self):
        return self._clean(self._fleet.pos_ned_m, 3)

    @functools.cached_property
    def true_vel(self):
        return self._clean(self._fleet.vel_ned_mps, 3)

    @functools.cached_property
    def pos(self):
        return self._clean(self._field.nav.est_pos, 3) if self._modelled else self.true_pos

    @functools.cached_property
    def vel(self):
        return self._clean(self._field.nav.est_vel, 3) if self._modelled else self.true_vel

    @functools.cached_property
    def gnss(self):
        if not self._modelled:
            return np.full((self.n, len(GNSS_COLUMNS)), np.nan)
        now = self.sim_us * 1e-6 if self._gnss_now_s is None else self._gnss_now_s
        g = self._field.nav.gnss_rows(now)
        model = ~np.isnan(g[:, 0])
        g[model, 1:] = finite_rows(g[model, 1:])
        return g

    @functools.cached_property
    def accel_body(self):
        return (self._clean(self._fleet.accel_body_mps2, 3) if self._field is not None
                else np.zeros((self.n, 3)))

    @functools.cached_property
    def wind(self):
        return (self._clean(self._fleet.wind_ned_mps, 3) if self._field is not None
                else np.zeros((self.n, 3)))

    @functools.cached_property
    def euler(self):
        return self._clean(self._fleet.euler_rad, 3)

    @functools.cached_property
    def quat(self):
        return unit_quaternions(self._clean(self._fleet.quat_wxyz, 4))

    @functools.cached_property
    def rates(self):
        return self._clean(self._fleet.rates_body_rps, 3)

    @functools.cached_property
    def airspeed(self):
        return self._clean(self._fleet.airspeed_mps)

    @functools.cached_property
    def throttle(self):
        return self._clean(self._fleet.throttle)

    @functools.cached_property
    def mode(self):
        return np.asarray(self._cmd.mode, np.int64)

    @functools.cached_property
    def armed(self):
        return np.asarray(self._cmd.armed, bool)

    @functools.cached_property
    def on_ground(self):
        g = getattr(self._fleet, "on_ground", None)
        return np.asarray(g, bool) if g is not None else np.zeros(self.n, bool)

    @functools.cached_property
    def accel_sp(self):
        return self._clean(self._cmd.accel_ned_mps2, 3)

    @functools.cached_property
    def hold_alt(self):
        return self._clean(self._cmd.hold_alt_m)

    @functools.cached_property
    def hold_speed(self):
        return self._clean(self._cmd.hold_speed_mps)

    @functools.cached_property
    def attitude_sp(self):
        att = getattr(self._cmd, "attitude", None)
        return (self._clean(att, 3) if att is not None and len(att) == self.n
                else np.zeros((self.n, 3)))

    def pos_geodetic(self, origin):
        """telemetry_rows._geodetic of pos and vel, once a tick."""
        if self._geo is None:
            from sitl.fix_kernels import geodetic_rows
            self._geo = geodetic_rows(self.pos, self.vel, origin)
        return self._geo

    def take(self, idx) -> Rows:
        return taken(self, idx)


def message(msgid: int, rows: Rows, origin, k: int = 0):
    """Row k's message as a pymavlink object (a one-off reply, or the reference the
    packed frames are checked against)."""
    msgtype, make = FIELDS[msgid]
    values = make(rows, origin)
    m = len(rows.sysid)
    width = dict(zip(msgtype.ordered_fieldnames, msgtype.array_lengths))
    args = []
    for name in msgtype.fieldnames:
        a = np.asarray(values.get(name, 0))
        shape = (m, width[name]) if width[name] else (m,)
        args.append(np.broadcast_to(a, shape)[k].tolist())
    return msgtype(*args)


class Telemetry:
    """The streams of ``endpoints`` (sitl.endpoint), one host's vehicles."""

    def __init__(self, fleet, cmd, endpoints, epoch_us: int, field=None):
        self.fleet, self.cmd, self.endpoints, self.epoch_us = fleet, cmd, endpoints, epoch_us
        self.field = field
        origins = {tuple(vars(ep.origin).values()) for ep in endpoints}
        assert len(origins) <= 1, "one origin a host"
        self.origin = endpoints[0].origin if endpoints else None
        self.links = [(e, link) for e, ep in enumerate(endpoints) for link in ep.links]
        # Each link's schedule rows, stacked; the links keep views of their rows.
        self.interval = np.array([link.interval for _, link in self.links]).reshape(-1, len(STREAM_IDS))
        self.next_due = np.array([link.next_due for _, link in self.links]).reshape(-1, len(STREAM_IDS))
        self.seq = np.array([link.mav.seq for _, link in self.links], np.int64)
        for r, (_, link) in enumerate(self.links):
            link.interval, link.next_due = self.interval[r], self.next_due[r]
            link.seq_at = (self.seq, r)
        self.vehicle_of_link = np.array([e for e, _ in self.links], np.int64)
        self._fleet_index = [ep.index for ep in endpoints]
        self._consts = ([ep.home_ned_m for ep in endpoints],
                        [ep.local_origin_ned_m for ep in endpoints],
                        [ep.boot_offset_us for ep in endpoints],
                        [ep.sysid for ep in endpoints],
                        [ep.control.autopilot for ep in endpoints])
        self._only = {COLUMN[m]: ap for m, ap in ONLY_FOR.items()}
        self._autopilot = np.asarray(self._consts[4], np.int64)
        self._incompat = np.array([mavlink_pack.IFLAG_SIGNED if link.mav.signing.sign_outgoing
                                   else 0 for _, link in self.links], np.uint8)
        self._tlogged = any(ep.tlog is not None for ep in endpoints)
        self._index = {id(ep): e for e, ep in enumerate(endpoints)}
        for ep in endpoints:
            ep.telemetry = self

    def rows(self) -> Rows:
        """Every vehicle's rows now (the host's fleet may hold more vehicles than these
        endpoints: theirs are taken)."""
        r = cast(Rows, FleetRows(self.fleet, self.cmd, self.epoch_us, *self._consts,
                                 field=self.field))
        if self._fleet_index != list(range(len(self._fleet_index))):
            r = r.take(np.asarray(self._fleet_index))
        return r

    def send(self) -> None:
        """Every stream due now, on every link, sent."""
        now = self.fleet.time_s
        iv, nd = self.interval, self.next_due
        due = (iv > 0.0) & (now + 1e-9 >= nd)
        if not due.any():
            return
        nd[due] = np.maximum(nd[due] + iv[due], now)
        link_r, col = np.nonzero(due)            # link by link, each in column order
        veh = self.vehicle_of_link[link_r]
        for c, ap in self._only.items():         # another personality's message
            keep = (col != c) | (self._autopilot[veh] == ap)
            link_r, col, veh = link_r[keep], col[keep], veh[keep]
        if len(link_r) == 0:
            return
        rows = self.rows()
        f = len(link_r)
        out = np.zeros((f, mavlink_pack.MAX_FRAME), np.uint8)
        lens = np.zeros(f, np.int64)
        # Each link's frames numbered from its seq on, in order.
        starts = np.flatnonzero(np.r_[True, link_r[1:] != link_r[:-1]])
        counts = np.diff(np.r_[starts, f])
        rank = np.arange(f) - np.repeat(starts, counts)
        first = link_r[starts]
        seq0 = self.seq[first]
        seq = (np.repeat(seq0, counts) + rank) & 0xFF
        self.seq[first] = (seq0 + counts) & 0xFF
        incompat = self._incompat[link_r]
        for c in np.unique(col).tolist():
            sel = np.flatnonzero(col == c)
            msgtype, make = FIELDS[STREAM_IDS[c]]
            if c in _COUNTED:          # what only the endpoints know: those due only
                sub, src = rows.take(veh[sel]), np.arange(len(sel))
                self._fill_counters(c, sub, veh[sel])
            else:                      # numpy's cost is per call: every vehicle at once
                sub, src = rows, veh[sel]
            mavlink_pack.frames(msgtype, make(sub, self.origin), len(sub.sysid), seq[sel],
                                rows.sysid[veh[sel]],
                                AUTOPILOT_COMPID, incompat[sel], out, lens, sel, src)
        for j in np.flatnonzero(incompat[starts]).tolist():     # the signed links
            link = self.links[int(first[j])][1]
            keep_near_wall_clock(link.mav)
            s = link.mav.signing
            mavlink_pack.sign(out, lens, np.arange(starts[j], starts[j] + counts[j]),
                              s.secret_key, s.link_id, s.timestamp + np.arange(counts[j]))
            s.timestamp += int(counts[j])
        stamps = None
        if self._tlogged:
            stamp = self.epoch_us + int(now * 1e6)       # sitl.tlog's stamp
            stamps = np.repeat(mavlink_pack.stamp_bytes([stamp]), f, axis=0)
        buf, dgrams, records, record_at = mavlink_pack.datagrams(out, lens, link_r,
                                                                 STREAM_DATAGRAM_BYTES, stamps)
        data = buf.tobytes()
        if records is not None:
            rec = records.tobytes()
            for j, r in enumerate(first.tolist()):
                ep = self.endpoints[self.links[r][0]]
                if ep.tlog is not None:
                    a, b = int(record_at[starts[j]]), int(record_at[starts[j] + counts[j]])
                    ep.tlog.write_records(rec[a:b])
        for a, b, n, r in dgrams.tolist():
            e, link = self.links[r]
            self.endpoints[e].send_datagram(link, data[a:b], n)

    def message(self, ep, msgid: int):
        """Endpoint ``ep``'s stream ``msgid`` now, as a pymavlink message (a one-off
        request); None for another personality's message."""
        e = self._index[id(ep)]
        if msgid in ONLY_FOR and ONLY_FOR[msgid] != self._autopilot[e]:
            return None
        sub = self.rows().take(np.array([e]))
        self._fill_counters(COLUMN[msgid], sub, np.array([e]))
        return message(msgid, sub, self.origin)

    def _fill_counters(self, c: int, sub: Rows, veh: np.ndarray) -> None:
        """What only the endpoints know, for the streams that carry it."""
        msgid = STREAM_IDS[c]
        if msgid == _HEARTBEAT:
            sub.custom_mode = np.array([self.endpoints[v].control.custom_mode
                                        for v in veh.tolist()], np.int64)
            # Only the host's rows carry it (telemetry_rows.heartbeat reads it if there).
            setattr(sub, "crashed", np.array([self.endpoints[v].control.crashed
                                              for v in veh.tolist()], bool))
        elif msgid == _SYS_STATUS:
            bad = [self.endpoints[v].counters["rx_bad"] for v in veh.tolist()]
            ok = [self.endpoints[v].counters["rx_msgs"] for v in veh.tolist()]
            sub.rx_errors = np.array(bad, np.int64)
            sub.rx_total = np.array(ok, np.int64) + sub.rx_errors
            # Only the host's rows carry it (telemetry_rows.sys_status reads it if there).
            setattr(sub, "fence_bits", np.array([self.endpoints[v].control.fence.sys_status_bits()
                                                 for v in veh.tolist()], np.int64).reshape(-1, 3))
        elif msgid == _EXTENDED_SYS_STATE:
            # TAKEOFF and LANDING are the modes' (sitl.vehicle_logic.landed_state).
            setattr(sub, "landed_state", np.array([self.endpoints[v].control.landed_state
                                                   for v in veh.tolist()], np.int64))



_HEARTBEAT, _SYS_STATUS = mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_SYS_STATUS
_EXTENDED_SYS_STATE = mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
_COUNTED = {COLUMN[_HEARTBEAT], COLUMN[_SYS_STATUS], COLUMN[_EXTENDED_SYS_STATE]}
