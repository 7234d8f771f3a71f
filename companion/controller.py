"""One vehicle's formation controller: whom to follow, and the acceleration to fly.

Pure and clock-free: the companion process feeds it bus states and its own state from
MAVLink; the lockstep runner feeds it the same from the in-process plant. Time is UTC
(``time_utc_s``: its own fix's and every peer state's, companion.fix "Clock"), the one
clock every vehicle of a swarm shares; in the SITL it is simulated UTC, so a sped-up run
behaves as a real-time one. The main leader's virtual leader runs from
``start_utc_s``, the time of its first own fix unless the runner sets it (the moment
the formation is engaged).

Leader choice (docs/references.md: MAVSDK smart swarm, "follow the next leader up the chain,
or promote and hold"): walk up the chain from the configured leader and take the first
vehicle that is alive (liveliness token present) and whose state is fresher than
``max_state_age_s``; the slot is composed along the chain (companion.graph.slot_to), so
the follower keeps its place in the shape. With no live leader up the chain the vehicle
holds the course, altitude and speed it had, and says so in its status. The main leader
follows the scenario's virtual leader (companion.trajectory).

A peer state more than ``max_state_age_s`` older or newer than our own fix is not live.
Peer states are dead-reckoned to the current time (pos + vel * age), as Paparazzi's
formation does: the bus delivers them a few ms late and at their own rate; (19)'s
radius about each neighbour grows by what its state's age can hide
(law.collision_radius), and past ``max_state_age_s`` a peer is no neighbour at all,
as it is no leader. They are kept as they come (the bus codec's tuples, or arrays);
the neighbour test is plain float arithmetic and only the leader's state and the near
neighbours become arrays, since ten peers' worth of 3-vector numpy calls was a third of
a guidance tick.

With ``leader_feedforward`` (not in the paper, off by default) a follower adds its slot's
acceleration to the behaviours' sum: the leader's acceleration, estimated from
successive bus velocities (first-order filtered), plus the centripetal term of a slot
fixed in the leader's velocity frame as that frame turns at w = v x a / |v|^2:
    a_ff = a_L + w x (w x r),   r = the slot's offset from the leader in NED.
The paper's constant-gain behaviours alone need a steady error to make a turn's
centripetal acceleration, and down a front-mode chain those errors add up.

With ``slot_frame = "leader_path"`` (not in the paper) the controller keeps a short
track of each vehicle up its chain and flies to the slot on its leader's past path
(companion.path_slot) as to a moving point: the four behaviours with d_e = 0 about that
point, its acceleration fed forward. ``leader_weight`` blends the main leader's
reference at the composed slot into the own leader's (predecessor-and-leader
information), in either slot frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from companion import law
from companion.graph import FormationGraph
from companion.guidance import (
    GuidanceOutput,
    GuidanceParams,
    Slot,
    azimuth_elevation,
    guidance_command,
    slot_vector,
    velocity_frame_dcm,
)
from companion.path_slot import Track, slot_on_track
from messages.bus import VehicleState

STALE_RESYNC = 10          # older states in a row from one peer: its sequence restarted
ACCEL_FILTER_TAU_S = 0.3   # smooths the finite-difference leader acceleration
TRACK_MIN_SPEED_MPS = 8.0  # the slowest a leader flies: how far back its track must reach
TRACK_MARGIN_S = 2.0
ROLE_MAIN_LEADER = "main_leader"
ROLE_FOLLOWER = "follower"
GUIDANCE_FORMATION = "formation"
GUIDANCE_HOLD = "hold"


@dataclass
class Counters:
    states_accepted: int = 0
    states_stale: int = 0        # sequence number not newer than the last one (reorder, replay)
    states_ignored: int = 0      # our own sysid, or a vehicle not in the graph
    leader_switches: int = 0
    holds: int = 0


@dataclass(frozen=True)
class Decision:
    accel_ned_mps2: np.ndarray
    role: str
    mode: str                    # GUIDANCE_FORMATION or GUIDANCE_HOLD
    leader_sysid: int | None     # None: the virtual leader (main leader) or hold
    guidance: GuidanceOutput | None


@dataclass
class _Hold:
    vel_ned_mps: np.ndarray
    down_m: float


class FormationController:
    def __init__(self, sysid: int, graph: FormationGraph, params: GuidanceParams,
                 trajectory=None, max_state_age_s: float = 0.5):
        self.sysid = sysid
        self.graph = graph
        self.params = params
        self.node = graph.node(sysid)
        self.is_main_leader = self.node.leader is None
        if self.is_main_leader and trajectory is None:
            raise ValueError(f"{self.node.name} is the main leader: it needs a trajectory")
        self.trajectory = trajectory
        self.max_state_age_s = max_state_age_s
        self.peers: dict[int, VehicleState] = {}
        self.pos_sigma_m = 0.0                      # our own, as update() was last told
        self._nbr_d_n: list[float] | None = None    # the near peers' (19) radii
        self.peer_accel: dict[int, np.ndarray] = {}
        self.gone: set[int] = set()
        self._stale_run: dict[int, int] = {}
        self.counters = Counters()
        self.leader_sysid: int | None = self.node.leader
        self.start_utc_s: float | None = None
        self._hold: _Hold | None = None
        self._known = set(graph.sysids)
        self._chain = graph.chain(sysid)[1:]
        self._slots = {a: graph.slot_to(sysid, a) for a in self._chain}
        # Each ancestor's own slot on the track of the one above it in the chain.
        self._up = {a: (b, graph.slot_to(a, b)) for a, b in zip(self._chain, self._chain[1:])}
        self._path = params.slot_frame == "leader_path"
        horizon = max((float(slot_vector(s)[0]) for s in self._slots.values()), default=0.0)
        self._track_horizon_s = max(horizon, 0.0) / TRACK_MIN_SPEED_MPS + TRACK_MARGIN_S
        self.tracks: dict[int, Track] = {}

    # -- inputs ---------------------------------------------------------------------
    def on_state(self, state: VehicleState) -> bool:
        """Keep a peer's state if it is newer than the last one; False if ignored.

        A state does not revive a peer whose liveliness token vanished: a state queued
        before the DELETE must not bring a dead leader back; only a new token does."""
        if state.sysid == self.sysid or state.sysid not in self._known:
            self.counters.states_ignored += 1
            return False
        last = self.peers.get(state.sysid)
        if last is not None and state.seq <= last.seq:
            self.counters.states_stale += 1
            # One bogus state with a huge seq (anyone on the bus can publish one; the
            # tag is not security) would otherwise make every genuine state after it
            # stale while the peer's token lives: after a run, follow the new sequence.
            run = self._stale_run[state.sysid] = self._stale_run.get(state.sysid, 0) + 1
            if run < STALE_RESYNC:
                return False
        self._stale_run[state.sysid] = 0
        self.peers[state.sysid] = state
        self._estimate_accel(last, state)
        if self._path and state.sysid in self._slots:
            track = self.tracks.setdefault(state.sysid, Track(self._track_horizon_s))
            track.add(state.time_utc_s, state.pos_ned_m, state.vel_ned_mps, state.turn_rate_rps)
        self.counters.states_accepted += 1
        return True

    def on_liveliness(self, sysid: int, alive: bool) -> None:
        """A vanished token forgets the peer's state; a new token (a restarted companion,
        whose sequence numbers start again from 1) starts it afresh."""
        if alive:
            if sysid in self.gone:
                self.gone.discard(sysid)
                self._forget(sysid)
        else:
            self.gone.add(sysid)
            self._forget(sysid)

    def _forget(self, sysid: int) -> None:
        self.peers.pop(sysid, None)
        self.peer_accel.pop(sysid, None)
        self.tracks.pop(sysid, None)

    def _estimate_accel(self, last: VehicleState | None, state: VehicleState) -> None:
        if not self.params.leader_feedforward:
            return
        dt = state.time_utc_s - last.time_utc_s if last is not None else 0.0
        if last is None or not 1e-3 < dt < self.max_state_age_s:
            self.peer_accel[state.sysid] = np.zeros(3)
            return
        raw = (np.asarray(state.vel_ned_mps, float) - np.asarray(last.vel_ned_mps, float)) / dt
        prev = self.peer_accel.get(state.sysid, raw)
        self.peer_accel[state.sysid] = prev + (raw - prev) * (dt / (ACCEL_FILTER_TAU_S + dt))

    def _slot_feedforward(self, leader: int, vel_leader: np.ndarray, slot: Slot) -> np.ndarray:
        a_l = self.peer_accel.get(leader)
        if a_l is None:
            return np.zeros(3)
        v2 = float(vel_leader @ vel_leader)
        if v2 < self.params.v_leader_min_mps ** 2:
            return a_l
        w = np.cross(vel_leader, a_l) / v2
        r = -(velocity_frame_dcm(vel_leader).T @ slot_vector(slot))   # slot offset, NED
        return a_l + np.cross(w, np.cross(w, r))

    # -- the decision ---------------------------------------------------------------
    def live_state(self, sysid: int, time_utc_s: float) -> VehicleState | None:
        st = self.peers.get(sysid)
        if st is None or sysid in self.gone or not st.valid:
            return None
        # Older than max_state_age_s is dead; as far ahead of our own clock is a peer on a
        # wrong clock (a 10 s step its companion has not caught), not a fresh state.
        return st if law.live(time_utc_s, st.time_utc_s, self.max_state_age_s) else None

    def _extrapolated(self, st: VehicleState, time_utc_s: float) -> tuple[float, float, float]:
        """The peer's position dead-reckoned to time_utc_s (plain floats: it runs for every
        peer on every guidance tick). Backwards too: a state up to max_state_age_s newer
        than our fix (a peer simulated on another host whose clock runs a little ahead
        of ours, or our own fix read late) taken as it is would put that peer V * age
        ahead of where it is at our time: 7.5 m at 0.5 s and 15 m/s."""
        return law.dead_reckoned(time_utc_s, st.time_utc_s, st.pos_ned_m, st.vel_ned_mps,
                                 st.turn_rate_rps, self.max_state_age_s)

    def choose_leader(self, time_s: float) -> tuple[int | None, Slot | None]:
        for ancestor in self._chain:
            if self.live_state(ancestor, time_s) is not None:
                return ancestor, self._slots[ancestor]
        return None, None

    def _neighbours(self, pos, vel, time_s: float):
        """The peers within their (19) radius now (d_N grown by what their state's age can
        hide: law.collision_radius), or by avoid_horizon_s at the rate they are closing
        (law.near_ahead), as lists of positions and velocities (plain floats),
        in the order they were first heard (the order of (19)'s sum); their radii go to
        self._nbr_d_n."""
        own = (float(pos[0]), float(pos[1]), float(pos[2]))
        own_vel = (float(vel[0]), float(vel[1]), float(vel[2]))
        horizon = self.params.avoid_horizon_s
        d_n, max_age, gone = self.params.d_n_m, self.max_state_age_s, self.gone
        k = self.params.d_n_sigmas
        accel, clock = self.params.collision_accel_max_mps2, self.params.collision_clock_error_s
        pos_list, vel_list, radii = [], [], []
        for sysid, st in self.peers.items():
            if not st.valid or not law.live(time_s, st.time_utc_s, max_age) or sysid in gone:
                continue
            v = st.vel_ned_mps
            p = law.dead_reckoned(time_s, st.time_utc_s, st.pos_ned_m, v, st.turn_rate_rps, max_age)
            if k > 0.0:                 # the pair's radius grows with both uncertainties
                d_n = self.params.d_n_m + k * math.hypot(self.pos_sigma_m, st.pos_sigma_m)
            r = law.collision_radius(d_n, law.state_age(time_s, st.time_utc_s, max_age), v,
                                     accel, clock)
            if law.near_ahead(p, v, own, own_vel, r, horizon):
                pos_list.append(p)
                vel_list.append(v)
                radii.append(r)
        if not pos_list:
            self._nbr_d_n = None
            return None, None
        self._nbr_d_n = radii
        return pos_list, vel_list

    def update(self, time_utc_s: float, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray,
               pos_sigma_m: float = 0.0) -> Decision:
        """``pos_sigma_m``: our own position's 1-sigma horizontal error per axis (what we
        publish; GuidanceParams.d_n_sigmas uses it)."""
        self.pos_sigma_m = float(pos_sigma_m) if math.isfinite(pos_sigma_m) else 0.0
        time_s = time_utc_s
        pos = np.asarray(pos_ned_m, dtype=float)
        vel = np.asarray(vel_ned_mps, dtype=float)
        nbr_pos, nbr_vel = self._neighbours(pos, vel, time_s)
        if self.is_main_leader:
            if not hasattr(self.trajectory, "at"):
                # kind = "autopilot" (companion.trajectory.AutopilotFlown): nothing to fly.
                raise RuntimeError(f"{self.node.name} is flown by its own autopilot: its "
                                   "companion decides nothing")
            if self.start_utc_s is None:
                self.start_utc_s = time_utc_s
            vl = self.trajectory.at(time_utc_s - self.start_utc_s)
            out = guidance_command(pos, vel, vl.pos_ned_m, vl.vel_ned_mps, Slot(0.0), self.params,
                                   nbr_pos, nbr_vel, a_ff_ned_mps2=vl.acc_ned_mps2,
                               nbr_d_n_m=self._nbr_d_n)
            return Decision(_finite(out.a_ned_mps2), ROLE_MAIN_LEADER, GUIDANCE_FORMATION, None, out)

        leader, slot = self.choose_leader(time_s)
        if leader != self.leader_sysid:
            self.counters.leader_switches += 1
            self.leader_sysid = leader
        if leader is None:
            if self._hold is None:
                self.counters.holds += 1
                self._hold = _Hold(np.array([vel[0], vel[1], 0.0]), float(pos[2]))
            return self._hold_decision(self._hold, pos, vel, nbr_pos, nbr_vel)
        self._hold = None
        main = self.graph.main_leader
        w = self.params.leader_weight
        blend = w > 0.0 and leader != main and self.live_state(main, time_s) is not None
        if self._path:
            out = self._follow_path(time_s, pos, vel, leader, slot, nbr_pos, nbr_vel,
                                    (main, w) if blend else None)
        else:
            out = self._follow_slot(time_s, pos, vel, leader, slot, nbr_pos, nbr_vel)
            if blend:
                to_main = self._follow_slot(time_s, pos, vel, main, self._slots[main],
                                            nbr_pos, nbr_vel)
                out = replace(out, a_ned_mps2=np.array(law.blend(
                    out.a_ned_mps2.tolist(), to_main.a_ned_mps2.tolist(), w)))
        return Decision(_finite(out.a_ned_mps2), ROLE_FOLLOWER, GUIDANCE_FORMATION, leader, out)

    def _follow_slot(self, time_s, pos, vel, leader, slot, nbr_pos, nbr_vel) -> GuidanceOutput:
        """The paper's law (21) about a slot in the leader's velocity frame (8)."""
        st = self.peers[leader]
        ff = (self._slot_feedforward(leader, np.asarray(st.vel_ned_mps, float), slot)
              if self.params.leader_feedforward else None)
        return guidance_command(pos, vel, self._extrapolated(st, time_s), st.vel_ned_mps,
                                slot, self.params,
                                nbr_pos, nbr_vel, a_ff_ned_mps2=ff,
                               nbr_d_n_m=self._nbr_d_n)

    def _follow_path(self, time_s, pos, vel, leader, slot, nbr_pos, nbr_vel,
                     blend) -> GuidanceOutput:
        """The behaviours with d_e = 0 about the slot on the leader's track, whose
        acceleration is fed forward; the status keeps the real leader's geometry."""
        p = self.params
        track = self.tracks[leader]
        # Past its newest state the leader moves with its own slot on the track of the
        # one above it, while that one is live (path_slot.Track.predicted).
        up = self._up.get(leader)
        track.lead = (self.tracks[up[0]], up[1], p.v_leader_min_mps) \
            if up is not None and up[0] in self.tracks and \
            self.live_state(up[0], time_s) is not None else None
        ref_p, ref_v, ref_a = slot_on_track(track, time_s, slot,
                                            p.v_leader_min_mps, p.path_preview_s)
        if blend is not None:
            main, w = blend
            mp, mv, ma = slot_on_track(self.tracks[main], time_s, self._slots[main],
                                       p.v_leader_min_mps, p.path_preview_s)
            ref_p, ref_v, ref_a = ((1 - w) * ref_p + w * mp, (1 - w) * ref_v + w * mv,
                                   (1 - w) * ref_a + w * ma)
        out = guidance_command(pos, vel, ref_p, ref_v, Slot(0.0), self.params,
                               nbr_pos, nbr_vel, a_ff_ned_mps2=ref_a,
                               nbr_d_n_m=self._nbr_d_n)
        st = self.peers[leader]
        s_vl = velocity_frame_dcm(np.asarray(st.vel_ned_mps, float)) @ (
            np.array(self._extrapolated(st, time_s)) - pos)
        az, el = azimuth_elevation(s_vl)
        return replace(out, dist_m=math.hypot(*s_vl), az_rad=az, el_rad=el)

    def _hold_decision(self, h: _Hold, pos, vel, nbr_pos, nbr_vel) -> Decision:
        # A virtual leader at our own horizontal position, at the altitude we had, moving
        # with the horizontal velocity we had: velocity alignment (3) holds course and
        # speed, distance adjustment (1) with d_e = 0 holds the altitude, and collision
        # avoidance still works.
        target, vel_held = law.hold_reference(pos.tolist(), h.vel_ned_mps, h.down_m)
        out = guidance_command(pos, vel, target, vel_held, Slot(0.0), self.params,
                               nbr_pos, nbr_vel,
                               nbr_d_n_m=self._nbr_d_n)
        return Decision(_finite(out.a_ned_mps2), ROLE_FOLLOWER, GUIDANCE_HOLD, None, out)


def _finite(a: np.ndarray) -> np.ndarray:
    """No NaN or Inf ever leaves the companion: a non-finite command becomes zero."""
    x, y, z = np.asarray(a, dtype=float).tolist()
    return np.array(law.finite_or_zero((x, y, z)))
