"""The Zenoh bus contract: key layout, vehicle state payload, vehicle status payload.

Producers and consumers
-----------------------
Each companion k publishes its own ``state`` (``[companion] state_rate_hz``), the same
frame again as its ``summary`` (SUMMARY_RATE_HZ), its ``status`` (2 Hz), and declares a
liveliness token. A companion does not take every other vehicle's state: it subscribes
to what it needs (paper section 2.1: "a follower can acquire ... its leader via
communication"), so that at constant density its inbound traffic does not grow with the
swarm (companion.interest says which keys, and why that is enough):

- its leader, and the next vehicles up its leader chain (the ones it re-links to if the
  leader is lost), by sysid in whatever cell they are: ``vehicle_states_selector``;
- the vehicles that can come near it: the states published in the 3 x 3 block of
  horizontal cells around its own, ``cell_states_selector`` (collision avoidance (19)).

Zenoh filters at the source: a state goes to a peer only if that peer declared a
subscriber its key matches. The launcher and ground tools read the ``summary`` keys
(``all_summaries_selector``); they may subscribe to anything. Nothing here opens a
session: this module is the contract, pure and socket-free.

Key layout (every key under ``swarm/<swarm_id>/``)
--------------------------------------------------
- ``swarm/<id>/vehicle/<sysid>/state/<cell>`` FOLLOW_TARGET frame, see "State payload"
- ``swarm/<id>/vehicle/<sysid>/summary``      the same frame, SUMMARY_RATE_HZ
- ``swarm/<id>/vehicle/<sysid>/status``       UTF-8 JSON, see "Status payload"
- ``swarm/<id>/alive/<sysid>``                liveliness token (presence, no payload)

``swarm_id`` is 1-32 characters of ``[A-Za-z0-9_-]`` (one key chunk, no wildcards);
``sysid`` is the MAVLink system id 1..254 in canonical decimal (no sign, no leading zero).
``parse_key`` returns None for any other key.

Cells: ``<cell>`` is ``c<n>_<e>``, the horizontal cell of the scenario's shared NED frame
(messages.frames; never a vehicle's own local frame) the sender is in, n = floor(north /
L), e = floor(east / L), canonical decimal, |n|, |e| <= MAX_CELL_INDEX. The cell size L
is not on the wire: every companion derives it from the scenario they share
(companion.interest, with the hysteresis by which a sender changes cell). A state's key
is where its sender says it is; the payload's position is what a receiver uses.

State payload, version 3: one MAVLink 2 FOLLOW_TARGET (id 144, common.xml) frame
-------------------------------------------------------------------------------
Why this encoding: it is a standard message whose schema a third party already has
(pymavlink, MAVSDK, ArduPilot's AP_Follow read it), the frame carries the sender's sysid
and an X.25 CRC with the message's CRC_EXTRA (so corruption and schema mismatch are
caught), and MAVLink 2 signing authenticates it without changing the layout (below).
Fields whose standard meaning we honour are readable as-is by a standard follower:

=============== ============================================================ =============
field           content                                                      precision
=============== ============================================================ =============
header sysid    VehicleState.sysid (1..254); compid 191 (onboard computer)   exact
header seq      low byte of VehicleState.seq (standard loss detection)       exact
timestamp       round(time_utc_s * 1000): UTC of the fix, ms since 1970      0.5 ms
est_capabilities bit0 POS | bit1 VEL = 0b11 if valid else 0; bits 2,3 CLEAR  exact
lat, lon        geodetic position, degE7 (WGS-84)                            0.5e-7 deg
alt             altitude AMSL, m (float32)                                   float32
vel[3]          vel_ned_mps, NED, m/s (float32)                              |v|*6e-8
acc[3]          REPURPOSED: float32(pos_ned_m), the high part                see below
rates[3]        REPURPOSED: float32(pos_ned_m - acc), the low part           see below
attitude_q[4]   REPURPOSED: turn_rate_rps, 0, 0, 0 (version 3, below)           float32
position_cov[3] pos_sigma_m^2 (north, east; 0: unknown), 0 (down)           float32
custom_state    bits 0-31 VehicleState.seq, bits 32-39 STATE_VERSION,        exact
                bits 40-63 swarm_tag(swarm_id) (CRC-32 of the id, low 24 bits)
=============== ============================================================ =============

Turn rate (version 3): the sender's horizontal course rate, rad/s, positive turning right
(clockwise seen from above), within +-MAX_TURN_RATE_RPS, from its own fixes over
companion.path_slot.TURN_RATE_WINDOW_S (companion.path_slot.TurnRate). A receiver brings
a late state to its own time as a coordinated turn at that rate (companion.law.predicted),
which is exact in a steady turn where a straight line is off by w v tau^2 / 2 (9 m at
0.24 rad/s, 15 m/s, 0.5 s late, docs/companion.md). It is the sender's because the sender
sees its own velocity at its fix rate, where a receiver only has the states that reach
it, late and thinned by loss. It rides in attitude_q[0] with est_capabilities bit 3
(ATT+RATES) clear, so a standard reader ignores it as it ignores the repurposed acc and
rates; the frame's length, and so every ``[radio]`` class's byte budget, is version 2's.
A state of another version is refused and counted as such (``OTHER_VERSION``): a swarm
whose companions disagree on the contract says so instead of flying on half of it.

Time (version 2; version 1 carried ms since the scenario start, one clock per run):
the UTC at which the sender's autopilot measured the position, from its GLOBAL_POSITION_INT
``time_boot_ms`` and its SYSTEM_TIME (companion.fix, "Clock"). FOLLOW_TARGET's standard
``timestamp`` is ms since boot; ours is ms since the Unix epoch, because boot clocks
differ between aircraft and a receiver compares a peer's time with its own. Accepted
between MIN_UTC_S (2000-01-01) and MAX_UTC_S (2100-01-01).

Frame: pos_ned_m is the NED frame tangent to WGS-84 at the scenario's ``[origin]``, made
by every sender from its own GLOBAL_POSITION_INT (messages.frames), never from its
autopilot's LOCAL_POSITION_NED.

NED position: lat/lon in degE7 quantise to ~1.1 cm and the flat-earth map adds its own
rounding, so they are not the exact channel. ``pos_ned_m`` travels as a float32 pair
``hi + lo`` ("double-single"): within the accepted |pos| <= 1e6 m the error is below
|pos| * 2**-48 < 1e-8 m. ``acc`` and ``rates`` are the fields the spec marks valid only
through est_capabilities bits 2 (ACCEL) and 3 (ATT+RATES), which we keep clear, so a
standard reader that honours those bits ignores our repurposed values. The swarm tag
catches a misconfigured peer on the wrong swarm even if keys were bridged; it is not
security (signing is).

``decode_state`` never raises: anything that is not exactly one valid frame of this
contract gives None, and the caller counts the drop (``check_state`` also says why).
Rejected: not MAVLink 2, wrong length, bad CRC, other message id, sysid out of 1..254 or
not the one the key names, wrong version, wrong swarm tag, NaN/Inf in any float,
est_capabilities other than 0 or 3, |pos| > 1e6 m, speed > 100 m/s, |lo| > 0.05 m,
lat/lon out of range, time outside [MIN_UTC_S, MAX_UTC_S]; and signed frames when no
key is given.

Signed states (a swarm key configured: ``[security] key_file``)
---------------------------------------------------------------
With a ``messages.signing.BusSigner`` passed in, ``encode_state`` signs the frame with
MAVLink 2 signing under the swarm key (incompat flag 0x01, link_id BUS_LINK_ID, a 48-bit
timestamp in 10 us since 2015-01-01 that strictly increases per sender, signature =
SHA-256(key + header + payload + crc + link_id + timestamp)[:6]), and ``check_state``
refuses, in this order: an unsigned frame ("unsigned"); a signature that is not the
key's ("bad_signature": a wrong key, or any byte changed, e.g. a bumped seq under an old
signature); a timestamp already accepted from the same (sysid, link_id), or left of
that stream's replay window (older than the 64th newest accepted, or more than 1 s
behind the newest: messages.signing.REPLAY_WINDOW, REPLAY_WINDOW_S), or a first one more
than a minute behind the receiver's wall clock ("replayed"). A genuine state that a
radio delivers after a newer one is inside the window and taken: reordering is not a
replay (RFC 4303's anti-replay window). The receiver's window lives in its BusSigner and
survives a peer's restart, so a captured state is accepted at most once by that
receiver; the payload seq is still checked by the controller (a late state never
becomes the newest). The summary carries the very frame of a state (signed once), so a
reader of both a state key and the summary key sees the second copy as a replay: read
one or the other. A process without the key can neither
inject a state nor replay one. Liveliness tokens and status payloads are NOT signed: use
Zenoh's transport security (TLS, user/password, access control; see docs/security.md)
to keep strangers off the bus altogether.

Status payload, version 3 (UTF-8 JSON object, <= 4096 bytes)
-----------------------------------------------------------
``{"v": 3, "swarm": id, "sysid": k, "seq": n, "time_utc_s": t, "role": r, "leader": j|null,
"fix": f, "a_mps2": [|a1|, |a2|, |a3|, |a4|], "a_total_mps2": x, "counters": {name: int}}``
exactly these keys (a new field is a new version); role is one of ROLES; fix is one of
FIX_STATES (why the sender does, or does not, place itself: companion.fix); time_utc_s
is the sender's last own fix, 0 before it has one; a_mps2 are the saturated behaviour
magnitudes of (21)-(23); at most MAX_STATUS_COUNTERS counters (56: the companion's 50;
56 names of 32 characters with 19-digit values take 3.2 kB of the 4096 bytes). Version 2
allowed 48, which the companion's counters filled when the state's version-3 refusal
(bus_other_version) joined them.
Human- and tool-readable; it is not on the control path, so JSON's cost does not matter.

Over 500 lines, 130 of them the tables above: the keys and both payloads are one
versioned contract (STATE_VERSION, STATUS_VERSION) that every process imports from this
one place; its signing is messages.signing."""
from __future__ import annotations

import functools
import json
import math
import operator
import re
import struct
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping

from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:     # the codec itself needs no numpy; runners may hand it arrays
    import numpy as np

from messages.mavlink_datagram import frame_fields, pack_frame, scalar_positions, wire_positions
from messages.mavlink_profile import COMPANION_COMPID, SYSID_MAX, SYSID_MIN
from messages.signing import SIGNATURE_BLOCK_BYTES, BusSigner, signature_timestamp, signature_valid

STATE_VERSION = 3
STATUS_VERSION = 3
MAX_POS_M = 1e6
MAX_SPEED_MPS = 100.0
MAX_POS_SIGMA_M = 1000.0      # a published position uncertainty beyond this is nonsense
MAX_TURN_RATE_RPS = 3.0       # 4.6 times a 45 deg bank's at 15 m/s (0.65 rad/s)
MIN_UTC_S = 946_684_800.0      # 2000-01-01T00:00:00Z
MAX_UTC_S = 4_102_444_800.0    # 2100-01-01T00:00:00Z
MAX_STATUS_BYTES = 4096
MAX_STATUS_COUNTERS = 56         # version 2: 48, version 1: 32
# The summary stream (``.../summary``): every vehicle's state again, at this rate, for
# the launcher and ground views, which need all N states but not at the guidance rate.
# 10 Hz: the launcher times faults on the clock it reads there (0.1 s resolution against
# faults given to 1 s) and a map redrawn at 10 Hz looks continuous.
SUMMARY_RATE_HZ = 10.0
MAX_CELL_INDEX = 9_999_999       # |pos| <= MAX_POS_M = 1e6 m in cells of >= 0.1 m
ROLES = ("main_leader", "follower")
# Whether a companion can place its own vehicle in the swarm's frame and clock (companion.fix).
FIX_OK = "ok"
FIX_NO_POSITION = "no_position"
FIX_STALE_POSITION = "stale_position"
FIX_POSITION_JUMP = "position_jump"
FIX_NO_CLOCK = "no_clock"
FIX_STALE_CLOCK = "stale_clock"
FIX_CLOCK_STEP = "clock_step"
FIX_STATES = (FIX_OK, FIX_NO_POSITION, FIX_STALE_POSITION, FIX_POSITION_JUMP, FIX_NO_CLOCK,
              FIX_STALE_CLOCK, FIX_CLOCK_STEP)

_SWARM_ID_RE = re.compile(r"[A-Za-z0-9_-]{1,32}")
_SYSID_RE = re.compile(r"[1-9][0-9]{0,2}")
# A cell index in canonical decimal: no sign on zero, no leading zeros, at most 7 digits.
_CELL_RE = re.compile(r"c(0|-?[1-9][0-9]{0,6})_(0|-?[1-9][0-9]{0,6})")
_CAP_VALID = 0b11  # est_capabilities: POS (bit 0) | VEL (bit 1)
_MAX_LO_M = 0.05   # float32 half-ulp at 1e6 m is 0.031 m
_F32 = struct.Struct("<f")
_IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED   # 0x01

# FOLLOW_TARGET's wire layout, from pymavlink's own tables (fields in wire order, each
# field's element count): where each field sits in the tuple its unpacker returns.
_FT = mavlink2.MAVLink_follow_target_message
_FT_VALUES = sum(_FT.lengths)
_AT = wire_positions(_FT)


def _array_at(name: str) -> slice:
    at = _AT[name]
    assert isinstance(at, slice), name
    return at


_TIMESTAMP, _CUSTOM, _LAT, _LON, _ALT, _CAPS = scalar_positions(
    _FT, "timestamp", "custom_state", "lat", "lon", "alt", "est_capabilities")
_VEL, _ACC, _RATES, _Q, _COV = (_array_at(k) for k in ("vel", "acc", "rates", "attitude_q", "position_cov"))
# custom_state's byte offset in the payload: the second field in wire order, after the
# uint64 timestamp (asserted against pymavlink's table).
_CUSTOM_OFFSET = 8
assert _FT.ordered_fieldnames[:2] == ["timestamp", "custom_state"] and _FT.unpacker.format[:3] == "<QQ"


# ----------------------------------------------------------------------------- keys

Cell = tuple[int, int]     # (north index, east index) of a horizontal cell, see "Cells"


def check_swarm_id(swarm_id: str) -> str:
    if not isinstance(swarm_id, str) or not _SWARM_ID_RE.fullmatch(swarm_id):
        raise ValueError(f"swarm id {swarm_id!r}: expected 1-32 characters of [A-Za-z0-9_-]")
    return swarm_id


def _check_sysid(sysid: int) -> int:
    if isinstance(sysid, bool) or not isinstance(sysid, int) or not SYSID_MIN <= sysid <= SYSID_MAX:
        raise ValueError(f"sysid {sysid!r}: expected an integer in [{SYSID_MIN}, {SYSID_MAX}]")
    return sysid


def cell_chunk(cell: Cell) -> str:
    """The key chunk of a cell: ``c<north>_<east>``, canonical decimal, e.g. ``c-3_12``."""
    n, e = cell
    for x in (n, e):
        if isinstance(x, bool) or not isinstance(x, int) or abs(x) > MAX_CELL_INDEX:
            raise ValueError(f"cell {cell!r}: expected two integers within +-{MAX_CELL_INDEX}")
    return f"c{n}_{e}"


def state_key(swarm_id: str, sysid: int, cell: Cell) -> str:
    """Where vehicle ``sysid`` publishes its state while it is in ``cell``."""
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/{_check_sysid(sysid)}/state/{cell_chunk(cell)}"


def summary_key(swarm_id: str, sysid: int) -> str:
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/{_check_sysid(sysid)}/summary"


def status_key(swarm_id: str, sysid: int) -> str:
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/{_check_sysid(sysid)}/status"


def alive_key(swarm_id: str, sysid: int) -> str:
    return f"swarm/{check_swarm_id(swarm_id)}/alive/{_check_sysid(sysid)}"


def vehicle_states_selector(swarm_id: str, sysid: int) -> str:
    """Vehicle ``sysid``'s states in whatever cell it is (a leader, followed by id)."""
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/{_check_sysid(sysid)}/state/*"


def cell_states_selector(swarm_id: str, cell: Cell) -> str:
    """The states of every vehicle in ``cell`` (the neighbours, followed by place)."""
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/*/state/{cell_chunk(cell)}"


def all_states_selector(swarm_id: str) -> str:
    """Every state at the full state rate: N - 1 streams into each subscriber. For tools
    that must see everything at once; a view of the whole swarm wants the summaries."""
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/*/state/*"


def all_summaries_selector(swarm_id: str) -> str:
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/*/summary"


def all_status_selector(swarm_id: str) -> str:
    return f"swarm/{check_swarm_id(swarm_id)}/vehicle/*/status"


def all_alive_selector(swarm_id: str) -> str:
    return f"swarm/{check_swarm_id(swarm_id)}/alive/*"


@dataclass(frozen=True)
class BusKey:
    swarm_id: str
    kind: str  # "state" | "summary" | "status" | "alive"
    sysid: int
    cell: Cell | None = None   # a state's cell; None for the other kinds


def parse_key(key: str) -> BusKey | None:
    """The parts of a key of this layout, or None if it is not exactly one."""
    if not isinstance(key, str):
        return None
    return _parse_key(key)


@functools.lru_cache(maxsize=4096)
def _parse_key(key: str) -> BusKey | None:
    # Cached: a swarm uses a few hundred keys (sysid x cell), each seen many times a
    # second, and the answer is immutable. Bounded, since anyone on the bus can make up keys.
    parts = key.split("/")
    cell = None
    if len(parts) == 6 and parts[0] == "swarm" and parts[2] == "vehicle" and parts[4] == "state":
        m = _CELL_RE.fullmatch(parts[5])
        if m is None:
            return None
        cell = (int(m[1]), int(m[2]))
        if max(map(abs, cell)) > MAX_CELL_INDEX:
            return None
        swarm, sysid_s, kind = parts[1], parts[3], "state"
    elif len(parts) == 5 and parts[0] == "swarm" and parts[2] == "vehicle" \
            and parts[4] in ("summary", "status"):
        swarm, sysid_s, kind = parts[1], parts[3], parts[4]
    elif len(parts) == 4 and parts[0] == "swarm" and parts[2] == "alive":
        swarm, sysid_s, kind = parts[1], parts[3], "alive"
    else:
        return None
    if not _SWARM_ID_RE.fullmatch(swarm) or not _SYSID_RE.fullmatch(sysid_s):
        return None
    sysid = int(sysid_s)
    if not SYSID_MIN <= sysid <= SYSID_MAX:
        return None
    return BusKey(swarm, kind, sysid, cell)


def swarm_tag(swarm_id: str) -> int:
    """24-bit tag of a swarm id carried in custom_state (misconfiguration check only)."""
    return _swarm_tag(check_swarm_id(swarm_id))


@functools.lru_cache(maxsize=64)
def _swarm_tag(swarm_id: str) -> int:
    return zlib.crc32(swarm_id.encode()) & 0xFFFFFF


# ---------------------------------------------------------------------------- state

@dataclass(frozen=True)
class VehicleState:
    """One vehicle's kinematic state as its companion publishes it.

    pos_ned_m / vel_ned_mps are in the scenario's shared NED frame (messages.frames);
    lat/lon/alt is the same position, geodetic, for third parties. time_utc_s is when the
    sender's autopilot measured it, in UTC (s since 1970). valid False means "I am
    alive but my estimate is not usable" (guidance must not follow it).
    """
    sysid: int
    seq: int
    time_utc_s: float
    # As the codec decodes them, tuples; a runner may hand numpy arrays of 3.
    pos_ned_m: tuple[float, float, float] | np.ndarray
    vel_ned_mps: tuple[float, float, float] | np.ndarray
    lat_deg: float
    lon_deg: float
    alt_m: float
    valid: bool = True
    # 1-sigma horizontal position error per axis, m, as the sender's receiver reports it
    # (GPS_RAW_INT h_acc / sqrt 2); 0: unknown. FOLLOW_TARGET position_cov[0..1] = sigma^2.
    pos_sigma_m: float = 0.0
    # Its horizontal course rate, rad/s, positive right (version 3: "Turn rate" above).
    turn_rate_rps: float = 0.0


def _finite(*xs: float) -> bool:
    """All finite, by one isfinite of the sum: NaN and +-Inf propagate through a sum
    (Inf - Inf is NaN), and a sum of finite values here can't overflow float64 (they are
    float32 fields or physical states). A generator over 23 isfinite calls was a sixth
    of the companion's CPU at 10 peers x 50 Hz."""
    return math.isfinite(sum(xs))


def _state_problem(s: VehicleState) -> str | None:
    """Why a state breaks the contract, or None. Shared by encode and decode."""
    if isinstance(s.sysid, bool) or not isinstance(s.sysid, int) or not SYSID_MIN <= s.sysid <= SYSID_MAX:
        return f"sysid {s.sysid!r} not in [{SYSID_MIN}, {SYSID_MAX}]"
    if isinstance(s.seq, bool) or not isinstance(s.seq, int) or not 0 <= s.seq < 2**32:
        return f"seq {s.seq!r} not a uint32"
    if len(s.pos_ned_m) != 3 or len(s.vel_ned_mps) != 3:
        return "pos_ned_m and vel_ned_mps need 3 components"
    floats = (s.time_utc_s, *s.pos_ned_m, *s.vel_ned_mps, s.lat_deg, s.lon_deg, s.alt_m,
              s.turn_rate_rps)
    if not _finite(*floats):
        return "non-finite value"
    if not MIN_UTC_S <= s.time_utc_s <= MAX_UTC_S:
        return f"time_utc_s {s.time_utc_s} not in [{MIN_UTC_S}, {MAX_UTC_S}]"
    if math.hypot(*s.pos_ned_m) > MAX_POS_M:
        return f"|pos_ned_m| > {MAX_POS_M} m"
    if math.hypot(*s.vel_ned_mps) > MAX_SPEED_MPS:
        return f"speed > {MAX_SPEED_MPS} m/s"
    if not (-90.0 <= s.lat_deg <= 90.0 and -180.0 <= s.lon_deg <= 180.0):
        return "lat/lon out of range"
    if abs(s.alt_m) > MAX_POS_M:
        return "alt_m out of range"
    if abs(s.turn_rate_rps) > MAX_TURN_RATE_RPS:
        return f"|turn_rate_rps| > {MAX_TURN_RATE_RPS} rad/s"
    sigma = s.pos_sigma_m
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or \
            not (math.isfinite(sigma) and 0.0 <= sigma <= MAX_POS_SIGMA_M):
        return "pos_sigma_m out of range"
    return None


def _f32(x: float) -> float:
    return _F32.unpack(_F32.pack(x))[0]


def encode_state(state: VehicleState, swarm_id: str, signer: BusSigner | None = None) -> bytes:
    """One MAVLink 2 FOLLOW_TARGET frame, signed if ``signer`` is given. Raises
    ValueError for a state that breaks the contract (a programming error in the sender:
    it would be dropped by every reader)."""
    problem = _state_problem(state)
    if problem:
        raise ValueError(f"VehicleState breaks the bus contract: {problem}")
    hi = [_f32(p) for p in state.pos_ned_m]
    lo = [p - h for p, h in zip(state.pos_ned_m, hi)]
    custom = (state.seq & 0xFFFFFFFF) | (STATE_VERSION << 32) | (swarm_tag(swarm_id) << 40)
    caps = _CAP_VALID if state.valid else 0
    lat, lon = round(state.lat_deg * 1e7), round(state.lon_deg * 1e7)
    if signer is None:             # every state at the state rate: pymavlink's object costs
        wire: list = [0.0] * _FT_VALUES
        wire[_TIMESTAMP], wire[_CUSTOM] = round(state.time_utc_s * 1000.0), custom
        wire[_LAT], wire[_LON], wire[_ALT], wire[_CAPS] = lat, lon, state.alt_m, caps
        wire[_VEL], wire[_ACC], wire[_RATES] = state.vel_ned_mps, hi, lo
        wire[_Q] = (state.turn_rate_rps, 0.0, 0.0, 0.0)
        var = state.pos_sigma_m * state.pos_sigma_m
        wire[_COV] = (var, var, 0.0)
        return pack_frame(_FT, tuple(wire), state.seq, state.sysid, COMPANION_COMPID)
    mav = mavlink2.MAVLink(None, srcSystem=state.sysid, srcComponent=COMPANION_COMPID)
    mav.seq = state.seq & 0xFF
    mav.signing.secret_key = signer.key
    mav.signing.link_id = signer.link_id
    mav.signing.timestamp = signer.next_timestamp()
    mav.signing.sign_outgoing = True
    msg = mav.follow_target_encode(
        timestamp=round(state.time_utc_s * 1000.0), est_capabilities=caps, lat=lat, lon=lon,
        alt=state.alt_m, vel=list(state.vel_ned_mps), acc=hi,
        attitude_q=[state.turn_rate_rps, 0.0, 0.0, 0.0], rates=lo,
        position_cov=[state.pos_sigma_m ** 2, state.pos_sigma_m ** 2, 0.0], custom_state=custom)
    return bytes(msg.pack(mav))


def state_seq_hint(data: bytes) -> int:
    """The seq a state frame claims (custom_state's low 32 bits), read without checking
    anything, or 0: for ordering frames before they are checked, never for trusting one."""
    at = 10 + _CUSTOM_OFFSET
    return int.from_bytes(data[at:at + 4], "little") if len(data) >= at + 4 else 0


# Why check_state refused a frame.
INVALID = "invalid"                # not one valid frame of this contract
UNSIGNED = "unsigned"              # a key is configured and the frame is not signed
BAD_SIGNATURE = "bad_signature"    # signed, but not with our key (or altered)
REPLAYED = "replayed"              # genuine, but not newer than what we accepted
OTHER_VERSION = "other_version"    # our swarm's, of another STATE_VERSION
REFUSALS = (INVALID, UNSIGNED, BAD_SIGNATURE, REPLAYED, OTHER_VERSION)


def decode_state(data: bytes, swarm_id: str, expected_sysid: int | None = None,
                 signer: BusSigner | None = None) -> VehicleState | None:
    """The state in one frame, or None if the bytes are not exactly one valid frame of
    this contract for this swarm (and from expected_sysid, if given; signed with the
    signer's key and not a replay, if a signer is given). Never raises."""
    return check_state(data, swarm_id, expected_sysid, signer)[0]


def check_state(data: bytes, swarm_id: str, expected_sysid: int | None = None,
                signer: BusSigner | None = None) -> tuple[VehicleState | None, str | None]:
    """(state, None) for a frame accepted, (None, one of REFUSALS) otherwise. With a
    signer, an accepted frame's timestamp is marked in its sender's replay window.
    Never raises."""
    try:
        return _decode_state(data, swarm_id, expected_sysid, signer)
    except Exception:  # noqa: BLE001 - arbitrary bytes may break pymavlink in any way
        return None, INVALID


def peek_state(data: bytes, swarm_id: str) -> VehicleState | None:
    """The state in one frame of this contract, signed or not, its signature NOT
    checked: what a ground view without the key (or whose key refuses the frame) can
    still draw, marked unverified. Never for control: anyone can forge what this takes.
    Every other check of ``check_state`` holds. Never raises."""
    try:
        return _decode_state(data, swarm_id, None, None, peek=True)[0]
    except Exception:  # noqa: BLE001 - arbitrary bytes may break pymavlink in any way
        return None


def _decode_state(data: bytes, swarm_id: str, expected_sysid: int | None,
                  signer: BusSigner | None, peek: bool = False) -> tuple[VehicleState | None, str | None]:
    buf = bytearray(data)
    # MAVLink 2 only, incompat_flags 0 or SIGNED, exactly one frame: header 10 + payload
    # + CRC 2 (+ signature block 13).
    if len(buf) < 12 or buf[0] != 0xFD or buf[2] not in (0, _IFLAG_SIGNED):
        return None, INVALID
    signed = buf[2] == _IFLAG_SIGNED
    if len(buf) != 12 + buf[1] + (SIGNATURE_BLOCK_BYTES if signed else 0):
        return None, INVALID
    if peek:
        pass
    elif signer is None:
        if signed:                 # no key to check it with: not ours to trust
            return None, INVALID
    elif not signed:
        return None, UNSIGNED
    elif not signature_valid(signer.key, buf):
        return None, BAD_SIGNATURE
    else:
        link_id, stamp = signature_timestamp(buf)
        if not signer.is_fresh(buf[5], link_id, stamp):
            return None, REPLAYED
    t = frame_fields(buf, _FT)         # pymavlink's decode minus its object: 5x as fast
    if t is None:
        return None, INVALID
    sysid = buf[5]
    if expected_sysid is not None and sysid != expected_sysid:
        return None, INVALID
    custom = t[_CUSTOM]
    if custom >> 40 != swarm_tag(swarm_id):
        return None, INVALID
    if (custom >> 32) & 0xFF != STATE_VERSION:
        return None, OTHER_VERSION
    caps = t[_CAPS]
    if caps != 0 and caps != _CAP_VALID:
        return None, INVALID
    hi, lo, vel = t[_ACC], t[_RATES], t[_VEL]
    if not _finite(t[_ALT], *vel, *hi, *lo, *t[_Q], *t[_COV]) or max(map(abs, lo)) > _MAX_LO_M:
        return None, INVALID
    cov, turn = t[_COV], t[_Q][0]
    if not (0.0 <= cov[0] <= MAX_POS_SIGMA_M ** 2) or abs(turn) > MAX_TURN_RATE_RPS:
        return None, INVALID
    # What _state_problem asks that the wire does not already answer (the test suite
    # checks every state taken here against _state_problem): the fields are finite
    # (checked above; hi + lo of finite float32 values is), the seq a uint32, the
    # vectors of 3, sigma the root of a checked variance.
    time_utc_s, pos = t[_TIMESTAMP] / 1000.0, tuple(map(operator.add, hi, lo))
    lat, lon, alt = t[_LAT] / 1e7, t[_LON] / 1e7, t[_ALT]
    if not (SYSID_MIN <= sysid <= SYSID_MAX and MIN_UTC_S <= time_utc_s <= MAX_UTC_S
            and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and abs(alt) <= MAX_POS_M
            and math.hypot(*pos) <= MAX_POS_M and math.hypot(*vel) <= MAX_SPEED_MPS):
        return None, INVALID
    state = VehicleState(
        sysid=sysid, seq=custom & 0xFFFFFFFF, time_utc_s=time_utc_s, pos_ned_m=pos,
        vel_ned_mps=vel, lat_deg=lat, lon_deg=lon, alt_m=alt, valid=caps == _CAP_VALID,
        pos_sigma_m=math.sqrt(cov[0]), turn_rate_rps=turn)
    if signer is not None and not peek:     # (a peek checked no signature to accept)
        signer.accept(sysid, link_id, stamp)
    return state, None


# --------------------------------------------------------------------------- status

@dataclass(frozen=True)
class VehicleStatus:
    """What a companion is doing, for people and tools (not on the control path).

    a_behaviours_mps2 = (|a1|, |a2|, |a3|, |a4|) after per-behaviour saturation (22)-(23);
    a_total_mps2 = |a| after the total bound on (21). counters: free-form non-negative
    event counts (e.g. state_tx, state_rx, drops).
    """
    sysid: int
    seq: int
    time_utc_s: float
    role: str
    leader_sysid: int | None
    a_behaviours_mps2: tuple[float, float, float, float]
    a_total_mps2: float
    counters: Mapping[str, int] = field(default_factory=dict)
    fix: str = FIX_OK


_COUNTER_RE = re.compile(r"[a-z][a-z0-9_]{0,31}")


def _status_problem(s: VehicleStatus) -> str | None:
    def is_int(x):
        return isinstance(x, int) and not isinstance(x, bool)
    if not is_int(s.sysid) or not SYSID_MIN <= s.sysid <= SYSID_MAX:
        return "bad sysid"
    if not is_int(s.seq) or not 0 <= s.seq < 2**32:
        return "bad seq"
    if not isinstance(s.time_utc_s, (int, float)) or isinstance(s.time_utc_s, bool) \
            or not (math.isfinite(s.time_utc_s) and 0 <= s.time_utc_s <= MAX_UTC_S):
        return "bad time_utc_s"
    if s.fix not in FIX_STATES:
        return f"fix {s.fix!r} not one of {FIX_STATES}"
    if s.role not in ROLES:
        return f"role {s.role!r} not one of {ROLES}"
    if s.leader_sysid is not None and (not is_int(s.leader_sysid)
                                       or not SYSID_MIN <= s.leader_sysid <= SYSID_MAX):
        return "bad leader_sysid"
    mags = (*s.a_behaviours_mps2, s.a_total_mps2)
    if len(s.a_behaviours_mps2) != 4 or not all(
            isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a)
            and 0 <= a < 1e4 for a in mags):
        return "bad acceleration magnitudes"
    if not isinstance(s.counters, Mapping) or len(s.counters) > MAX_STATUS_COUNTERS:
        return "bad counters"
    # The names as one tuple, checked once (every status of a swarm carries the same
    # few dozen); a plain int first, as JSON decodes them: a ground view decodes every
    # vehicle's status twice a second.
    if not _counter_names_ok(tuple(s.counters)) or not all(
            (type(v) is int or (isinstance(v, int) and not isinstance(v, bool))) and 0 <= v < 2**63
            for v in s.counters.values()):
        return "bad counters"
    return None


@functools.lru_cache(maxsize=256)
def _counter_names_ok(names: tuple) -> bool:
    return all(isinstance(k, str) and _COUNTER_RE.fullmatch(k) is not None for k in names)


def encode_status(status: VehicleStatus, swarm_id: str) -> bytes:
    problem = _status_problem(status)
    if problem:
        raise ValueError(f"VehicleStatus breaks the bus contract: {problem}")
    doc = {"v": STATUS_VERSION, "swarm": check_swarm_id(swarm_id), "sysid": status.sysid,
           "seq": status.seq, "time_utc_s": float(status.time_utc_s), "role": status.role,
           "leader": status.leader_sysid, "fix": status.fix,
           "a_mps2": [float(a) for a in status.a_behaviours_mps2],
           "a_total_mps2": float(status.a_total_mps2), "counters": dict(status.counters)}
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()


def decode_status(data: bytes, swarm_id: str, expected_sysid: int | None = None) -> VehicleStatus | None:
    """The status in one payload, or None. Never raises."""
    try:
        if len(data) > MAX_STATUS_BYTES:
            return None
        doc = json.loads(bytes(data).decode("utf-8"), parse_constant=_no_constants)
        if not isinstance(doc, dict) or set(doc) != _STATUS_KEYS:
            return None
        if doc["v"] != STATUS_VERSION or doc["swarm"] != swarm_id:
            return None
        if not isinstance(doc["a_mps2"], list) or not isinstance(doc["counters"], dict):
            return None
        status = VehicleStatus(
            sysid=doc["sysid"], seq=doc["seq"], time_utc_s=doc["time_utc_s"], role=doc["role"],
            leader_sysid=doc["leader"], a_behaviours_mps2=tuple(doc["a_mps2"]),
            a_total_mps2=doc["a_total_mps2"], counters=doc["counters"], fix=doc["fix"])
        if _status_problem(status) or (expected_sysid is not None and status.sysid != expected_sysid):
            return None
        return status
    except Exception:  # noqa: BLE001 - arbitrary bytes
        return None


_STATUS_KEYS = {"v", "swarm", "sysid", "seq", "time_utc_s", "role", "leader", "fix", "a_mps2",
                "a_total_mps2", "counters"}


def _no_constants(name: str):
    raise ValueError(f"JSON constant {name} not allowed")  # NaN, Infinity
