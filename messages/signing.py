"""MAVLink 2 signing, shared by every link that signs: the vehicle's endpoint (sitl), the
companion's autopilot link and the bus state codec (messages.bus).

What MAVLink 2 signing is (pymavlink computes and checks it): a signed frame has
incompat flag 0x01 and 13 more bytes, link_id (1) + timestamp (6, little-endian, 10 us
units since 2015-01-01 00:00 UTC) + signature (6), where signature = the first 6 bytes of
SHA-256(secret_key + header + payload + crc + link_id + timestamp). A MAVLink receiver keeps,
per stream (link_id, sysid, compid), the newest timestamp it accepted and refuses one
that is not newer (a replay); a stream it has never heard must not be more than a minute
behind its own clock. The bus (``BusSigner``) keeps a sliding window instead, as IPsec's
anti-replay does (RFC 4303 section 3.4.3): a radio reorders states, and under the strict
rule a genuine state overtaken by a newer one read as a replay.

Why a parser subclass: pymavlink 2.4.50 records a packet's timestamp as the stream's
newest BEFORE comparing the hash, so one forged packet with a future timestamp and a
genuine sender's ids makes every later genuine packet "old": a denial of service by
anyone who can reach the port, key or not. ``SignatureFirstMAVLink`` checks the hash
first and only then lets pymavlink do its timestamp bookkeeping.

Keys are 32 bytes of file (``read_key_file``); make one with
``head -c 32 /dev/urandom > swarm.key``. One swarm key signs every companion<->vehicle
link and every bus state; link ids keep the channels apart (``AUTOPILOT_LINK_ID``,
``BUS_LINK_ID`` for the companion; the vehicle numbers its own links 0, 1, ...).
"""
from __future__ import annotations

import bisect
import hashlib
import os
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from messages.config import ConfigError
from messages.mavlink_profile import UNSIGNED_ALLOWED_MSGIDS

SIGNING_EPOCH_S = 1420070400     # 2015-01-01 00:00 UTC
TICKS_PER_S = 100_000            # signing timestamps count 10 us
KEY_BYTES = 32
SIGNATURE_BLOCK_BYTES = 13       # link_id + 48-bit timestamp + 48-bit signature
NEW_STREAM_MAX_LAG = 60 * TICKS_PER_S   # pymavlink's (and the spec's) one minute
# The bus's replay window per (sysid, link_id): the last REPLAY_WINDOW timestamps it
# accepted (RFC 4303's recommended 64; 6.4 s of states at 10 Hz, 1.3 s at 50 Hz), and no
# further back than REPLAY_WINDOW_S behind the newest (a state that old is dead to every
# controller: max_state_age_s is 0.5 s by default).
REPLAY_WINDOW = 64
REPLAY_WINDOW_S = 1.0
AUTOPILOT_LINK_ID = 0            # the companion's MAVLink link to its autopilot
BUS_LINK_ID = 1                  # the companion's bus states (messages.bus)


def signing_now(clock=time.time) -> int:
    """The wall clock in signing units (10 us since 2015-01-01)."""
    return int((max(clock(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * TICKS_PER_S)


def signature_valid(key: bytes, frame: bytes | bytearray) -> bool:
    """True if the last 6 bytes of a signed MAVLink 2 frame are its signature under key.
    Checks the hash only (no timestamp, no replay state)."""
    if len(frame) < 12 + SIGNATURE_BLOCK_BYTES:
        return False
    h = hashlib.sha256(key)
    h.update(frame[:-6])
    return h.digest()[:6] == bytes(frame[-6:])


def signature_timestamp(frame: bytes | bytearray) -> tuple[int, int]:
    """(link_id, timestamp) of a signed frame."""
    return frame[-13], int.from_bytes(frame[-12:-6], "little")


class SignatureFirstMAVLink(mav.MAVLink):
    """pymavlink's parser with the signature checked before the replay timestamp is
    recorded (see the module doc)."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        if not signature_valid(self.signing.secret_key, msgbuf):
            return False
        return super().check_signature(msgbuf, srcSystem, srcComponent)


def setup_signing(m: mav.MAVLink, key: bytes, link_id: int, clock=time.time,
                  unsigned_allowed=UNSIGNED_ALLOWED_MSGIDS) -> None:
    """Sign everything m sends and refuse unsigned input except the message ids in
    ``unsigned_allowed`` (PX4's rule: HEARTBEAT, RADIO_STATUS), like pymavlink's
    mavutil ``setup_signing`` but with an explicit link id and clock."""
    if len(key) != KEY_BYTES:
        raise ValueError(f"signing key: {len(key)} bytes, expected {KEY_BYTES}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"link_id {link_id}: expected 0..255")
    m.signing.secret_key = bytes(key)
    m.signing.link_id = link_id
    m.signing.sign_outgoing = True
    allowed = frozenset(unsigned_allowed)
    m.signing.allow_unsigned_callback = lambda _mav, msgid: msgid in allowed
    m.signing.timestamp = signing_now(clock)


def keep_near_wall_clock(m: mav.MAVLink, clock=time.time) -> None:
    """pymavlink adds 1 per packet sent; keep the timestamp at least the wall clock, or a
    receiver that joins later sees a stream more than a minute old and drops it."""
    m.signing.timestamp = max(m.signing.timestamp, signing_now(clock))


def read_key_file(path: str | Path, what: str) -> bytes:
    """The 32 bytes of a key file; ConfigError naming ``what`` (e.g. the option or the
    scenario key) if it is missing, unreadable or not exactly 32 bytes."""
    try:
        key = Path(path).read_bytes()
    except OSError as e:
        raise ConfigError(f"{what}: cannot read {path}: {e.strerror or e}; expected a file "
                          f"of exactly {KEY_BYTES} bytes") from None
    if len(key) != KEY_BYTES:
        raise ConfigError(f"{what}: {path} holds {len(key)} bytes, expected exactly "
                          f"{KEY_BYTES} (e.g. head -c {KEY_BYTES} /dev/urandom > {Path(path).name})")
    return key


def write_new_key_file(path: str | Path, what: str) -> bytes:
    """A fresh random key, written to a new file ``path`` readable by its owner only
    (0600 from the first byte: created with that mode, never chmod-ed after). An
    existing file is never replaced (it may be someone's key): ConfigError naming
    ``what``."""
    key = os.urandom(KEY_BYTES)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise ConfigError(f"{what}: {path} already exists; expected no file there (a new "
                          "key is made for each run and never overwrites one): remove it "
                          "or choose another folder") from None
    except OSError as e:
        raise ConfigError(f"{what}: cannot create {path}: {e.strerror or e}") from None
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    return key


class BusSigner:
    """The swarm key as one bus participant holds it: signs its own states (a timestamp
    that strictly increases and stays at least the wall clock) and keeps, per (sysid,
    link_id), a replay window over the signature timestamps it accepted from the others.

    The window (RFC 4303 section 3.4.3's, over timestamps instead of sequence numbers: a
    sender's timestamps strictly increase, so each names one state): a timestamp newer
    than the newest slides it; one inside it that was never accepted is taken (a genuine
    state a radio delivered after a newer one); one already accepted (a duplicate, a
    replay) or left of it (older than the REPLAY_WINDOW-th newest accepted, or more than
    REPLAY_WINDOW_S behind the newest) is refused. Each timestamp is accepted at most
    once, so no replay gets through. Passed to messages.bus.encode_state / check_state;
    one per process, used from one thread. ``clock`` is the wall clock (seconds, Unix
    epoch)."""

    def __init__(self, key: bytes, link_id: int = BUS_LINK_ID, clock=time.time):
        if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
            raise ValueError(f"bus key: expected {KEY_BYTES} bytes")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id {link_id}: expected 0..255")
        self.key, self.link_id, self.clock = bytes(key), link_id, clock
        self.newest: dict[tuple[int, int], int] = {}
        # Per stream, the accepted timestamps inside the window, ascending.
        self._window: dict[tuple[int, int], list[int]] = {}
        self._timestamp = 0

    def next_timestamp(self) -> int:
        self._timestamp = max(self._timestamp + 1, signing_now(self.clock))
        return self._timestamp

    def is_fresh(self, sysid: int, link_id: int, timestamp: int) -> bool:
        """Inside this (sysid, link_id)'s window and never accepted; a stream heard for
        the first time may be at most NEW_STREAM_MAX_LAG behind our clock."""
        seen = self._window.get((sysid, link_id))
        if not seen:
            return timestamp + NEW_STREAM_MAX_LAG >= signing_now(self.clock)
        newest = seen[-1]
        if timestamp > newest:
            return True
        if newest - timestamp > REPLAY_WINDOW_S * TICKS_PER_S:
            return False
        if len(seen) >= REPLAY_WINDOW and timestamp < seen[0]:
            return False
        i = bisect.bisect_left(seen, timestamp)
        return i == len(seen) or seen[i] != timestamp

    def accept(self, sysid: int, link_id: int, timestamp: int) -> None:
        key = (sysid, link_id)
        seen = self._window.setdefault(key, [])
        if not seen or timestamp > seen[-1]:
            seen.append(timestamp)
        else:
            bisect.insort(seen, timestamp)
        if len(seen) > REPLAY_WINDOW:
            del seen[0]
        self.newest[key] = seen[-1]
