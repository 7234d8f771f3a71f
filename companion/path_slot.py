"""Slots on the leader's own path: a formation that keeps its shape through turns.

Not in the paper. The paper's slot (8)-(12) is fixed in the leader's CURRENT velocity
frame, so when the leader turns at rate w the slot of a follower r behind it swings
sideways at w x r: 37.6 m behind a leader turning at 0.24 rad/s that is 9 m/s, more
than a 15 m/s aircraft can follow. Here (``slot_frame = "leader_path"``) the slot lies
on the leader's past track instead, a curvilinear (Frenet-frame) formation:

- the slot vector [s_LF]^vL = (x, y, z) of (11)-(12) is split into its along-track part
  x and its lateral and vertical parts (y, z);
- the slot is where the leader was x / |v_L| seconds ago (arc length x back along its
  track), offset by (-y, -z) in the velocity frame the leader had THERE;
- the slot moves as that offset point moves: v = v_L + w x r and
  a = a_L + dw/dt x r + w x (w x r), with w = v_L x a_L / |v_L|^2 the leader frame's
  turn rate then. dw/dt matters: as the leader rolls into a turn, a follower 13.7 m out
  must gain 3.3 m/s within the second the roll takes.

So a follower repeats the leader's manoeuvre x / |v_L| seconds later, on a parallel
curve, and in straight flight the slot is exactly the paper's. Pure: a ``Track`` is a
time series the caller fills, and ``slot_on_track`` a function of it.
"""
from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np

from companion import law
from companion.guidance import Slot, slot_vector, velocity_frame_dcm
from messages.bus import MAX_TURN_RATE_RPS

ACCEL_HALF_WINDOW_S = 0.1   # central difference of velocities: noise over 0.2 s, lag none
# The turn rate the track is predicted at past its newest sample: the course change
# over about this long before it (a lag of half of it; a GNSS velocity's noise of
# 0.05 m/s at 15 m/s is 0.02 rad/s of rate over 0.2 s, against 0.24 rad/s in a 20 deg
# banked turn).
TURN_RATE_WINDOW_S = 0.2
MIN_SPEED_MPS = 1.0         # slower than this a course, and so a turn rate, is noise
# The largest speed rate the track predicts at: 1 g, beyond what an airframe's thrust or
# drag gives (a glitching fix is not a manoeuvre).
SPEED_RATE_MAX_MPS2 = 9.81
# Within this of its slot a vehicle is taken to fly it (Track.predicted): d_N, the
# paper's neighbourhood. Further off (rejoining after a cut link, 10-30 m) it flies its
# own way to the slot, and predicting it as keeping its offset from the slot brought a
# rejoining follower 1.76 m from the one behind it (v9_turn, 3 s cut; 2.82 m gated).
IN_SLOT_M = 5.0


class TurnRate:
    """A vehicle's own horizontal course rate from its fixes, the turn rate its state
    carries (messages.bus, "Turn rate"): the course change from the newest fix at least
    TURN_RATE_WINDOW_S older than the last to the last, as Track estimates it from the
    states it holds, here at the fix rate. ``add`` every fix (cheap), ``rate`` when a
    state goes out."""

    def __init__(self) -> None:
        self._t: deque[float] = deque()
        self._vel: deque[tuple] = deque()

    def add(self, t_s: float, vel_ned_mps) -> None:
        t, v = self._t, self._vel
        if t and t_s <= t[-1]:
            return
        t.append(t_s)
        v.append(vel_ned_mps)
        while len(t) > 1 and t[1] <= t_s - TURN_RATE_WINDOW_S:
            t.popleft()
            v.popleft()

    def rate(self) -> float:
        """Within the contract's bound (a course swung by a slow fix's noise over the
        first fixes, before the window fills, is not a turn)."""
        if not self._t:
            return 0.0
        w = law.course_rate(self._vel[0], self._vel[-1], self._t[-1] - self._t[0],
                            MIN_SPEED_MPS)
        return min(max(w, -MAX_TURN_RATE_RPS), MAX_TURN_RATE_RPS)


class Track:
    """One vehicle's recent (time, position, velocity) samples, oldest first, kept for
    ``horizon_s``. Times are whatever clock the caller uses. A sample that arrives late
    (after a newer one) is put in its place by its own time; past the newest sample the
    track is predicted (``predicted``): as its own slot on its leader's track moves, if
    the caller says which (``lead``), else as a coordinated turn at the rate it was
    turning then, that rate changing and its speed changing as they did over the last
    TURN_RATE_WINDOW_S (law.predicted_speeding), so a state 150 ms old still puts the
    leader where it is now, rolling into a turn or slowing too."""

    def __init__(self, horizon_s: float):
        self.horizon_s = float(horizon_s)
        self.t: list[float] = []
        self.pos: list[tuple[float, float, float]] = []
        self.vel: list[tuple[float, float, float]] = []
        self.turn_rate_rps = 0.0    # the newest samples' (TURN_RATE_WINDOW_S)
        self.speed_rate_mps2 = 0.0  # the speed's change over the same window
        self.turn_accel_rps2 = 0.0  # the carried turn rate's change over the same window
        self._rates: deque[tuple[float, float]] = deque()   # newest states' (t, turn rate)
        # The slot this vehicle flies on its own leader's track, if the caller knows it
        # (``predicted``): (that track, the slot, v_min_mps).
        self.lead: tuple[Track, Slot, float] | None = None
        self._lead_then: tuple = ()     # the slot at the newest sample, and what it was of

    def __len__(self) -> int:
        return len(self.t)

    def add(self, t_s: float, pos_ned_m, vel_ned_mps, turn_rate_rps: float | None = None) -> None:
        """A sample in its place by time; a second one at a time already held, or one
        older than the horizon, is ignored. ``turn_rate_rps``: the one its state carries
        (messages.bus, "Turn rate"), the sender's own estimate at its fix rate; without it,
        the track's own from the samples it holds."""
        t_s = float(t_s)
        p = (float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]))
        v = (float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2]))
        if self.t and t_s <= self.t[-1]:
            k = bisect.bisect_left(self.t, t_s)
            if self.t[k] == t_s or t_s < self.t[-1] - self.horizon_s:
                return
            self.t.insert(k, t_s)
            self.pos.insert(k, p)
            self.vel.insert(k, v)
        else:
            self.t.append(t_s)
            self.pos.append(p)
            self.vel.append(v)
            # Trim in blocks, so appending stays O(1) amortised.
            if len(self.t) > 64 and self.t[0] < t_s - 2.0 * self.horizon_s:
                k = bisect.bisect_left(self.t, t_s - self.horizon_s)
                del self.t[:k], self.pos[:k], self.vel[:k]
        if t_s != self.t[-1]:            # the newest sample's rates are the ones predicted at
            return
        k = max(bisect.bisect_right(self.t, self.t[-1] - TURN_RATE_WINDOW_S) - 1, 0)
        self.speed_rate_mps2 = _speed_rate(self.vel[k], self.vel[-1], self.t[-1] - self.t[k])
        if turn_rate_rps is not None:
            self.turn_rate_rps = turn_rate_rps
            r = self._rates
            r.append((t_s, turn_rate_rps))
            while len(r) > 1 and r[1][0] <= t_s - TURN_RATE_WINDOW_S:
                r.popleft()
            dt = t_s - r[0][0]
            self.turn_accel_rps2 = (turn_rate_rps - r[0][1]) / dt if dt > 0.0 else 0.0
            return
        self.turn_rate_rps = law.course_rate(self.vel[k], self.vel[-1], self.t[-1] - self.t[k],
                                             MIN_SPEED_MPS)

    def _slot_at_newest(self, lead: tuple[Track, Slot, float]) -> list:
        """``lead``'s slot's position and velocity at the newest sample (kept while
        neither track changes: a guidance tick asks for it several times)."""
        track, slot, v_min = lead
        key = (self.t[-1], len(track.t), track.t[-1], slot)
        if not self._lead_then or self._lead_then[0] != key:
            self._lead_then = (key, [x.tolist() for x in
                                     slot_motion(track, self.t[-1], slot, v_min)])
        return self._lead_then[1]

    def off_slot_m(self) -> float:
        """How far the newest sample is from its slot on ``lead`` (0 without one)."""
        if self.lead is None or not self.lead[0].t or not self.t:
            return 0.0
        p0 = self._slot_at_newest(self.lead)[0]
        a0, a1, a2 = self.pos[-1]
        return law.norm3(a0 - p0[0], a1 - p0[1], a2 - p0[2])

    def predicted(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Position and velocity at t_s past the newest sample. With ``lead`` set (the
        vehicle flies a path slot on that track) and the newest sample within
        IN_SLOT_M of its slot there: the newest sample moved as its slot moved since,
        so the vehicle keeps the offset from its slot it had then, in position and in
        velocity (``slot_motion``). A follower of the vehicle so sees the turn it is
        about to fly before its states say so: its own leader flew it x / |v| earlier,
        where the states are not as late. Without, or further from its slot (catching
        up, it flies its own way there): the coordinated turn at the newest turn rate
        plus half its change over the gap (the heading exact for a rate changing
        steadily), the speed changing at its newest rate."""
        lead = self.lead
        if lead is None or not lead[0].t or self.off_slot_m() > IN_SLOT_M:
            dt = t_s - self.t[-1]
            w = self.turn_rate_rps + 0.5 * self.turn_accel_rps2 * dt
            w = min(max(w, -MAX_TURN_RATE_RPS), MAX_TURN_RATE_RPS)
            return law.predicted_speeding(self.pos[-1], self.vel[-1], w,
                                          self.speed_rate_mps2, dt)
        p0, v0 = self._slot_at_newest(lead)
        p1, v1 = (x.tolist() for x in slot_motion(lead[0], t_s, lead[1], lead[2]))
        (a0, a1, a2), (b0, b1, b2) = self.pos[-1], self.vel[-1]
        return ((a0 + (p1[0] - p0[0]), a1 + (p1[1] - p0[1]), a2 + (p1[2] - p0[2])),
                (b0 + (v1[0] - v0[0]), b1 + (v1[1] - v0[1]), b2 + (v1[2] - v0[2])))

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at t_s: cubic Hermite between samples (positions and
        velocities both honoured), straight-line extrapolation before the oldest and
        the coordinated turn past the newest (``predicted``)."""
        ts = self.t
        if not ts:
            raise ValueError("empty track")
        if t_s >= ts[-1]:
            ahead = self.predicted(t_s)
            return np.array(ahead[0]), np.array(ahead[1])
        if t_s <= ts[0]:
            v0 = np.array(self.vel[0])
            return np.array(self.pos[0]) + v0 * (t_s - ts[0]), v0
        k = bisect.bisect_right(ts, t_s) - 1
        h = ts[k + 1] - ts[k]
        u = (t_s - ts[k]) / h
        p0, p1 = np.array(self.pos[k]), np.array(self.pos[k + 1])
        v0, v1 = np.array(self.vel[k]), np.array(self.vel[k + 1])
        u2, u3 = u * u, u * u * u
        pos = ((2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * v0
               + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * h * v1)
        return pos, v0 + (v1 - v0) * u

    def vel_at(self, t_s: float) -> tuple[float, float, float]:
        """Velocity at t_s, linear between samples, held before the oldest, turning as
        ``predicted`` past the newest (plain floats: the slot needs nine of these a
        guidance tick)."""
        ts = self.t
        if t_s >= ts[-1]:
            return self.predicted(t_s)[1]
        if t_s <= ts[0]:
            return self.vel[0]
        k = bisect.bisect_right(ts, t_s) - 1
        u = (t_s - ts[k]) / (ts[k + 1] - ts[k])
        (a0, a1, a2), (b0, b1, b2) = self.vel[k], self.vel[k + 1]
        return (a0 + (b0 - a0) * u, a1 + (b1 - a1) * u, a2 + (b2 - a2) * u)


def _speed_rate(vel_then, vel_now, dt_s: float) -> float:
    """The speed's rate of change between two velocities dt_s apart, within
    +-SPEED_RATE_MAX_MPS2 (zero over no time)."""
    if dt_s <= 0.0:
        return 0.0
    rate = (law.norm3(*vel_now) - law.norm3(*vel_then)) / dt_s
    return min(max(rate, -SPEED_RATE_MAX_MPS2), SPEED_RATE_MAX_MPS2)


def _kinematics(track: Track, t_s: float):
    """Velocity, acceleration, turn rate w = v x a / |v|^2 and dw/dt at t_s, by central
    differences of velocities ACCEL_HALF_WINDOW_S apart: one-sided before the oldest
    sample; past the newest the velocities are the predicted turn's, so there the
    acceleration is its centripetal one and dw/dt fades to zero (a late leader state
    no longer reads as the turn stopping)."""
    h = ACCEL_HALF_WINDOW_S
    lo = track.t[0]
    ts = [max(t_s + k * h, lo) for k in (-2, -1, 0, 1, 2)]
    vs = [track.vel_at(t) for t in ts]

    def rate(i: int, j: int, f) -> tuple[float, float, float]:
        dt = ts[j] - ts[i]
        if dt < 1e-9:
            return (0.0, 0.0, 0.0)
        a, b = f[i], f[j]
        return ((b[0] - a[0]) / dt, (b[1] - a[1]) / dt, (b[2] - a[2]) / dt)

    acc = {1: rate(0, 2, vs), 2: rate(1, 3, vs), 3: rate(2, 4, vs)}   # at t - h, t, t + h
    ws = {k: _turn_rate(vs[k], acc[k]) for k in (1, 3)}
    w_dot = rate(1, 3, ws)
    return vs[2], acc[2], _turn_rate(vs[2], acc[2]), w_dot


def _velocity_and_rate(track: Track, t_s: float):
    """_kinematics' velocity and turn rate at t_s alone, the same floats (three velocity
    reads instead of five)."""
    h = ACCEL_HALF_WINDOW_S
    lo = track.t[0]
    t0, t1, t2 = max(t_s - h, lo), max(t_s, lo), max(t_s + h, lo)
    a, v, b = track.vel_at(t0), track.vel_at(t1), track.vel_at(t2)
    dt = t2 - t0
    acc = ((b[0] - a[0]) / dt, (b[1] - a[1]) / dt, (b[2] - a[2]) / dt) if dt >= 1e-9 \
        else (0.0, 0.0, 0.0)
    return v, _turn_rate(v, acc)


def along_track_delay_s(slot: Slot, speed_mps: float, v_min_mps: float = 1.0) -> float:
    """How long ago the leader was where the slot is: its along-track distance over the
    leader's speed."""
    return float(slot_vector(slot)[0]) / max(speed_mps, v_min_mps)


def _slot_then(track: Track, t_s: float, slot: Slot, v_min_mps: float):
    """The slot's position and velocity at t_s, and the time and frame on the track
    they come from."""
    _, y, z = slot_vector(slot)
    t_then = t_s - along_track_delay_s(slot, math.hypot(*track.vel_at(t_s)), v_min_mps)
    p, _ = track.at(t_then)
    v, w = _velocity_and_rate(track, t_then)
    frame_then = velocity_frame_dcm(np.array(v))
    r = frame_then.T @ np.array([0.0, -y, -z])   # follower's offset, NED
    return p + r, np.array(v) + _cross(w, r), t_then, frame_then


def slot_motion(track: Track, t_s: float, slot: Slot,
                v_min_mps: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The slot's position and velocity (NED) at t_s: slot_on_track's without the
    acceleration."""
    pos, vel, _, _ = _slot_then(track, t_s, slot, v_min_mps)
    return pos, vel


def slot_on_track(track: Track, t_s: float, slot: Slot, v_min_mps: float = 1.0,
                  preview_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The slot's position and velocity (NED) at t_s, and its acceleration preview_s
    later (module docstring)."""
    _, y, z = slot_vector(slot)
    pos, vel, t_then, frame_then = _slot_then(track, t_s, slot, v_min_mps)
    v, a, w, w_dot = _kinematics(track, t_then + preview_s)
    frame_ahead = velocity_frame_dcm(np.array(v))
    r = frame_ahead.T @ np.array([0.0, -y, -z])
    acc_ahead = np.array(a) + _cross(w_dot, r) + _cross(w, _cross(w, r))
    # The preview looks ahead at how the slot's acceleration changes (a bank being
    # rolled in), in the slot's own frame: rotating the vector itself by the turn it
    # makes in preview_s would bias a steady turn.
    return pos, vel, frame_then.T @ (frame_ahead @ acc_ahead)


def _cross(a, b) -> np.ndarray:
    """a x b of 3-vectors: np.cross costs ~40 us a call, most of a guidance tick here."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def _turn_rate(v, a, v_min_mps: float = 1.0) -> tuple[float, float, float]:
    """The velocity frame's rotation rate w = v x a / |v|^2 (rad/s, NED)."""
    v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if v2 <= v_min_mps ** 2:
        return (0.0, 0.0, 0.0)
    return ((v[1] * a[2] - v[2] * a[1]) / v2, (v[2] * a[0] - v[0] * a[2]) / v2,
            (v[0] * a[1] - v[1] * a[0]) / v2)
