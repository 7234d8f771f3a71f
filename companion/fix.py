"""Own fix supervision: the vehicle placed in the swarm's frame, on the swarm's clock, or not
at all. Pure and socket-free (companion.link feeds it decoded messages; swarm.run.lockstep
feeds it the same messages built by the SITL's builders), so tests hit it with
hand-made numbers.

Frame. The position is GLOBAL_POSITION_INT (lat/lon 1e-7 deg, i.e. 1.1 cm; altitude AMSL
in mm; velocity NED in cm/s), converted exactly (messages.frames, WGS-84) into the NED
frame of the scenario's ``[origin]``, its velocity turned into that frame's axes. Why
GLOBAL_POSITION_INT and not LOCAL_POSITION_NED shifted by GPS_GLOBAL_ORIGIN: it is one
self-contained message (position, velocity and its own time_boot_ms), it is the faster
stream on PX4's onboard link (50 Hz against 30 Hz) and as fast on ArduPilot (both are in
the SRn_POSITION group), and it cannot be paired with a stale origin: an EKF that
resets its origin moves LOCAL_POSITION_NED and announces the new GPS_GLOBAL_ORIGIN only
when asked, while GLOBAL_POSITION_INT stays continuous. LOCAL_POSITION_NED, whose origin
is the vehicle's own, is never used. Altitudes are AMSL everywhere (the message, the
scenario's origin) and used as heights above the ellipsoid: the geoid undulation (about
50 m), common to the swarm, scales horizontal distances by 8e-6, 0.2 mm across a
formation.

Clock. A fix's time is ``time_boot_ms`` (the autopilot's, of that measurement) mapped to
UTC by the offset ``time_unix_usec - time_boot_ms`` of the autopilot's SYSTEM_TIME, whose
UTC comes from GNSS on a real aircraft and is simulated UTC in our SITL, so a sped-up run
keeps one consistent clock. Why not the companion computer's clock: it stamps when a
datagram was read, not when the vehicle measured, and in a sped-up SITL it runs slower
than the vehicles'. The host's clock is only compared with it (``clock_skew_ms`` in the
status) and used for link supervision and MAVLink signing timestamps. When they
disagree, the autopilot's UTC wins for the bus (every peer uses its own autopilot's, all
from GNSS); a deployment alarms on the skew.

Faults, each a ``FIX_*`` state (messages.bus) shown in the status, with a counter; in any
state but ``ok`` the companion neither flies guidance nor publishes a state (the
vehicle's own failsafe takes over when the setpoints stop), as for a lost fix:

- no_position: no GLOBAL_POSITION_INT yet, or none for ``absent_s`` (wall clock);
- stale_position: its time_boot_ms is not newer than the last one, or lags the vehicle's
  newest clock reading (SYSTEM_TIME) by more than ``max_fix_lag_s``;
- position_jump: it is more than ``jump_gate_m`` (+ 2 g over the gap) from where the last
  fix and its velocity put it; the new track is taken only after it has been
  self-consistent for ``confirm_s`` of vehicle time (an EKF reset), and a glitch that
  returns to the old track is forgotten at once;
- no_clock: no usable SYSTEM_TIME yet (absent, or time_unix_usec 0 or before 2000: the
  autopilot has no GNSS time);
- stale_clock: none for ``clock_max_age_s`` of vehicle time;
- clock_step: its offset moved by more than ``clock_step_tol_s`` from the one held; the
  new offset is taken after ``clock_confirm`` SYSTEM_TIMEs in a row agree with it (a
  reboot or a GNSS time fix), and a single outlier is forgotten.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from messages.bus import (
    FIX_CLOCK_STEP,
    FIX_NO_CLOCK,
    FIX_NO_POSITION,
    FIX_OK,
    FIX_POSITION_JUMP,
    FIX_STALE_CLOCK,
    FIX_STALE_POSITION,
    MAX_POS_M,
    MAX_SPEED_MPS,
    MIN_UTC_S,
)
from messages.frames import geodetic_to_ned_xyz, ned_vector_between_xyz

JUMP_GATE_M = 20.0          # 50 Hz fixes of a 15 m/s aircraft: 30 cm apart
JUMP_ACCEL_MPS2 = 2 * 9.81  # what the aircraft can do between two fixes
CONFIRM_S = 1.0
TRACK_MAX_GAP_S = 5.0       # beyond this the old track predicts nothing: start afresh
MAX_FIX_LAG_S = 0.5
ABSENT_S = 1.0
CLOCK_STEP_TOL_S = 0.2      # GNSS UTC against a crystal: us per second of drift
CLOCK_CONFIRM = 3           # SYSTEM_TIMEs, at the 1 Hz we ask for
CLOCK_MAX_AGE_S = 5.0
STALE_RESYNC = 10           # older fixes in a row: the vehicle's clock restarted


@dataclass(frozen=True)
class Origin:
    lat_deg: float
    lon_deg: float
    alt_m: float            # AMSL


@dataclass(frozen=True)
class PlacedFix:
    """Our vehicle in the swarm's frame and on the swarm's clock."""
    time_utc_s: float
    time_boot_ms: int
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    lat_deg: float
    lon_deg: float
    alt_m: float


def place_global_position(origin: Origin, lat_e7: int, lon_e7: int, alt_mm: int, vx_cms: int,
                          vy_cms: int, vz_cms: int) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """GLOBAL_POSITION_INT's fields -> (pos_ned_m, vel_ned_mps in the origin's axes, lat,
    lon, alt). The one conversion from an autopilot's position to the shared frame (its
    one fast copy, for a whole fleet's fixes at once: sitl.fix_kernels)."""
    p, v, lat, lon, alt = _place_floats(origin, lat_e7, lon_e7, alt_mm, vx_cms, vy_cms, vz_cms)
    return np.array(p), np.array(v), lat, lon, alt


def _place_floats(origin: Origin, lat_e7: int, lon_e7: int, alt_mm: int, vx_cms: int,
                  vy_cms: int, vz_cms: int):
    """place_global_position with tuples of floats (what the supervisor reads)."""
    lat, lon, alt = lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3
    pos = geodetic_to_ned_xyz(lat, lon, alt, origin.lat_deg, origin.lon_deg, origin.alt_m)
    vel = ned_vector_between_xyz((vx_cms * 0.01, vy_cms * 0.01, vz_cms * 0.01), lat, lon,
                                 origin.lat_deg, origin.lon_deg)
    return pos, vel, lat, lon, alt


class FixSupervisor:
    def __init__(self, origin: Origin, *, jump_gate_m: float = JUMP_GATE_M,
                 confirm_s: float = CONFIRM_S, max_fix_lag_s: float = MAX_FIX_LAG_S,
                 absent_s: float = ABSENT_S, clock_step_tol_s: float = CLOCK_STEP_TOL_S,
                 clock_confirm: int = CLOCK_CONFIRM, clock_max_age_s: float = CLOCK_MAX_AGE_S):
        self.origin = origin
        self.jump_gate_m, self.confirm_s, self.max_fix_lag_s = jump_gate_m, confirm_s, max_fix_lag_s
        self.absent_s, self.clock_step_tol_s = absent_s, clock_step_tol_s
        self.clock_confirm, self.clock_max_age_s = clock_confirm, clock_max_age_s
        self.counters: Counter = Counter()
        self.state = FIX_NO_POSITION
        self.offset_ms: float | None = None      # UTC ms - time_boot_ms
        self.clock_boot_ms: int | None = None    # time_boot_ms of the last SYSTEM_TIME taken
        self.newest_boot_ms: int | None = None
        self.skew_ms = 0                         # |vehicle UTC - host UTC| at the last SYSTEM_TIME
        self._clock_candidate: tuple[float, int] | None = None   # (offset, agreeing count)
        self._track: tuple[int, list[float], list[float]] | None = None      # boot ms, pos, vel
        self._candidate: tuple[int, int, list[float], list[float]] | None = None  # start ms, ...
        self._last_fix_ms: int | None = None
        self._stale_run = 0
        self._last_good_wall_s: float | None = None

    # -- the clock --------------------------------------------------------------------
    def on_system_time(self, time_unix_usec: int, time_boot_ms: int, host_utc_s: float) -> None:
        if time_unix_usec < MIN_UTC_S * 1e6:   # no UTC yet (no GNSS time): 0, or 1970 + uptime
            self.counters["clock_unset"] += 1
            return
        offset = time_unix_usec / 1000.0 - time_boot_ms
        if self.offset_ms is None or abs(offset - self.offset_ms) <= self.clock_step_tol_s * 1000:
            self.offset_ms, self.clock_boot_ms = offset, time_boot_ms   # follows slow drift
            self._clock_candidate = None
            self._newest(time_boot_ms)     # only a reading we take says what time it is
        else:
            c = self._clock_candidate
            n = c[1] + 1 if c is not None and abs(offset - c[0]) <= self.clock_step_tol_s * 1000 else 1
            self._clock_candidate = (offset, n)
            if n == 1:
                self.counters["clock_steps"] += 1
            if n >= self.clock_confirm:
                self.offset_ms, self.clock_boot_ms = offset, time_boot_ms
                self._clock_candidate = None
                self.newest_boot_ms = time_boot_ms
                self.counters["clock_reanchored"] += 1
        utc_s = (time_boot_ms + self.offset_ms) / 1000.0
        self.skew_ms = min(int(abs(utc_s - host_utc_s) * 1000), 2**62)

    def _newest(self, boot_ms: int) -> None:
        if self.newest_boot_ms is None or boot_ms > self.newest_boot_ms:
            self.newest_boot_ms = boot_ms

    def _clock_problem(self, boot_ms: int) -> str | None:
        if self.offset_ms is None:
            return FIX_NO_CLOCK
        if self._clock_candidate is not None:
            return FIX_CLOCK_STEP
        assert self.clock_boot_ms is not None
        if boot_ms - self.clock_boot_ms > self.clock_max_age_s * 1000:
            return FIX_STALE_CLOCK
        return None

    # -- the position -----------------------------------------------------------------
    def on_global_position(self, time_boot_ms: int, lat_e7: int, lon_e7: int, alt_mm: int,
                           vx_cms: int, vy_cms: int, vz_cms: int,
                           wall_s: float, placed=None) -> PlacedFix | None:
        """The fix placed and timed, or None (and ``state`` says why). ``placed``: what
        place_global_position gives for these fields, if the caller has it already
        (a row of a whole fleet's, placed at once: sitl.fix_kernels, swarm.run.lockstep)."""
        if not (-900_000_000 <= lat_e7 <= 900_000_000 and -1_800_000_000 <= lon_e7 <= 1_800_000_000):
            self.counters["fix_invalid"] += 1
            return None
        if self.newest_boot_ms is not None and \
                self.newest_boot_ms - time_boot_ms > self.max_fix_lag_s * 1000 and \
                (self._last_fix_ms is None or time_boot_ms > self._last_fix_ms):
            self.counters["fix_stale"] += 1        # behind the vehicle's own clock
            return self._refuse(FIX_STALE_POSITION)
        if self._last_fix_ms is not None and time_boot_ms <= self._last_fix_ms:
            self.counters["fix_stale"] += 1        # repeated or reordered
            self._stale_run += 1
            if self._stale_run < STALE_RESYNC:
                return self._refuse(FIX_STALE_POSITION)
            # A run of them: the autopilot rebooted (its boot clock restarted), or one
            # bogus fix far ahead got in. Follow the clock they carry; SYSTEM_TIME's new
            # offset is then a clock step, confirmed before anything flies on it.
            self.counters["fix_clock_resync"] += 1
            self._last_fix_ms = None
            self._track = self._candidate = None
            self._stale_run = 0
            return self.on_global_position(time_boot_ms, lat_e7, lon_e7, alt_mm, vx_cms, vy_cms,
                                           vz_cms, wall_s, placed)
        self._stale_run = 0
        # Plain floats: numpy's sum and element reads on 3-vectors cost more than the maths.
        if placed is not None:
            pos, vel, lat, lon, alt = placed
            p, v = pos.tolist(), vel.tolist()
        else:
            p, v, lat, lon, alt = _place_floats(self.origin, lat_e7, lon_e7, alt_mm, vx_cms,
                                                vy_cms, vz_cms)
        if not (math.isfinite(p[0] + p[1] + p[2] + v[0] + v[1] + v[2])
                and math.hypot(*p) <= MAX_POS_M and math.hypot(*v) <= MAX_SPEED_MPS):
            self.counters["fix_invalid"] += 1
            return None
        self._last_fix_ms = time_boot_ms
        if not self._consistent(time_boot_ms, p, v):
            return self._refuse(FIX_POSITION_JUMP)
        problem = self._clock_problem(time_boot_ms)
        if problem is not None:
            return self._refuse(problem)
        self._newest(time_boot_ms)         # only a fix we take says what time it is
        self.state = FIX_OK
        self._last_good_wall_s = wall_s
        assert self.offset_ms is not None
        if placed is None:             # the arrays only for a fix taken
            pos, vel = np.array(p), np.array(v)
        return PlacedFix((time_boot_ms + self.offset_ms) / 1000.0, time_boot_ms, pos, vel,
                         lat, lon, alt)

    def _refuse(self, state: str) -> PlacedFix | None:
        """None, with ``state`` saying why (counted once per change)."""
        if state != self.state:
            self.counters[f"fix_{state}"] += 1
        self.state = state
        return None

    def _predicts(self, track, boot_ms: int, pos: list[float]) -> bool:
        t_ms, p, v = track
        dt = (boot_ms - t_ms) / 1000.0
        gate = self.jump_gate_m + 0.5 * JUMP_ACCEL_MPS2 * dt * dt
        return math.dist(pos, (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)) <= gate

    def _consistent(self, boot_ms: int, pos: list[float], vel: list[float]) -> bool:
        """True if the fix continues the track (which it then extends)."""
        track = self._track
        if track is None or (boot_ms - track[0]) / 1000.0 > TRACK_MAX_GAP_S:
            self._track, self._candidate = (boot_ms, pos, vel), None
            return True
        if self._predicts(track, boot_ms, pos):
            self._track, self._candidate = (boot_ms, pos, vel), None
            return True
        c = self._candidate
        if c is not None and self._predicts(c[1:], boot_ms, pos):
            start_ms = c[0]
            if (boot_ms - start_ms) / 1000.0 >= self.confirm_s:
                self.counters["fix_reanchored"] += 1
                self._track, self._candidate = (boot_ms, pos, vel), None
                return True
            self._candidate = (start_ms, boot_ms, pos, vel)
            return False
        if c is None:
            self.counters["fix_jumps"] += 1
        self._candidate = (boot_ms, boot_ms, pos, vel)
        return False

    def check_absent(self, wall_s: float) -> None:
        """No good fix for ``absent_s`` of wall time: say so (nothing flies meanwhile)."""
        if self.state == FIX_OK and self._last_good_wall_s is not None \
                and wall_s - self._last_good_wall_s > self.absent_s:
            self._refuse(FIX_NO_POSITION)
