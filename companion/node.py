"""The companion's loop: MAVLink link + Zenoh bus + formation controller, wired. No maths.

One thread. Each turn waits (select) on the autopilot's socket for at most
MAX_WAIT_S, then, in this order: reads every datagram (link records), acts on the newest
own fix (guidance, setpoint out, own state published at ``state_rate_hz`` in the
cell it is in, companion.interest), drains the bus rings into the
controller (states first, then liveliness), and runs what is due by the wall clock
(lost link, command retries, OFFBOARD request, own HEARTBEAT, status). Guidance runs on
every own fix placed by companion.fix, so its rate is the GLOBAL_POSITION_INT rate we
ask for, and its clock is the fixes' UTC. A fix the supervisor cannot place (no or
stale position, a jump, no or stale clock, a clock step) is no fix: no guidance, no
setpoint, no state; the status's ``fix`` says why and the vehicle's own failsafe holds
it, as for a lost link.

OFFBOARD (PX4's rule, docs/references.md): the vehicle takes it only with a live setpoint
stream, so we ask once OFFBOARD_MIN_SETPOINTS setpoints have gone out since the link came
up, and ask again every OFFBOARD_RETRY_S while the HEARTBEAT says otherwise, but only
after the vehicle's own failsafe: a lost link, or a gap in our setpoint stream longer
than its offboard timeout (then it fell back to hold by itself). A vehicle that leaves
OFFBOARD while our setpoints flow was switched by a pilot or a ground station, and is
left in the mode they chose until the link is re-made (``released``). A vehicle that
timed out on setpoints lost one way only is taken for that choice too: the safe side.

ArduPilot (HEARTBEAT.autopilot 3): the same, with GUIDED (custom_mode 15) for OFFBOARD.
ArduPlane stays in GUIDED when our attitudes stop (after GUIDED_TIMEOUT it navigates its
GUIDED loiter again), so a vehicle that leaves GUIDED was always switched by someone
else: released, gap or not.

Output (companion.attitude): ``acceleration`` sends SET_POSITION_TARGET_LOCAL_NED,
``attitude`` SET_ATTITUDE_TARGET; ``auto`` asks for AUTOPILOT_VERSION at link-up and
sends attitudes until a PX4 vehicle's answer says it flies acceleration setpoints.

Over 400 lines: the loop and its variant for a leader its autopilot flies, which shares
all of it but the command path.
"""
from __future__ import annotations

import math
import select
import time
from collections import Counter, deque
from dataclasses import asdict

import numpy as np
from pymavlink.dialects.v20 import common as mav

from companion.attitude import ATTITUDE, OutputConfig, resolve_output
from companion.commands import CommandQueue
from companion.controller import ROLE_FOLLOWER, ROLE_MAIN_LEADER, Decision
from companion.interest import Interest, StateGate
from companion.link import AutopilotVersion, CommandAck, Heartbeat, LinkLost, LinkUp, OwnFix
from companion.path_slot import TurnRate
from companion.sortie import SortieGate
from messages.bus import VehicleState, VehicleStatus
from messages.mavlink_profile import (
    ARDUPLANE_MODES,
    AUTOPILOT_ARDUPILOT,
    SETPOINT_TIMEOUT_DEFAULT_S,
    companion_mode_name,
    companion_mode_request,
    in_companion_mode,
)

MAX_WAIT_S = 0.05              # the longest the loop sleeps: bus events are seen this late
STATUS_INTERVAL_S = 0.5        # ~2 Hz status on the bus
HEARTBEAT_INTERVAL_S = 1.0
OFFBOARD_MIN_SETPOINTS = 5
OFFBOARD_RETRY_S = 1.0
SETPOINT_LIVE_S = 0.2          # wall: our stream counts as running if the last one is this recent
LATENCY_SAMPLES = 20000

# What the status carries, in this order (messages.bus.MAX_STATUS_COUNTERS at most).
# link_up and bus_signed are 0/1 gauges (bus_signed 0: states go out unsigned and
# unsigned ones are taken, so anyone on the bus can steer this vehicle); in_offboard is
# 1 in OFFBOARD, 0 out of it, 2 when someone else took the vehicle out of OFFBOARD and
# the companion leaves it there; the rest count events.
STATUS_COUNTERS = (
    "link_up", "in_offboard", "guidance_runs", "setpoints_tx", "setpoints_refused",
    "state_tx", "state_rx", "bus_dropped", "bus_bad_key", "states_accepted", "states_stale",
    "states_ignored", "leader_switches", "holds", "own_fix_skipped",
    "mav_datagrams", "mav_bad", "mav_invalid", "mav_other_src", "link_lost",
    "offboard_requests", "offboard_entries", "cmd_ok", "cmd_refused", "cmd_no_ack",
    "peers_lost",
    # Signing (zero without a key): bus states refused, autopilot-link frames refused.
    "bus_unsigned", "bus_bad_signature", "bus_replayed", "mav_sig_refused", "bus_signed",
    # States of our swarm on another version of the contract (messages.bus, "Turn rate").
    "bus_other_version",
    # Own fix supervision (companion.fix): refusals and re-anchorings; clock_skew_ms is a
    # gauge, |autopilot UTC - this computer's UTC| at the last SYSTEM_TIME.
    "fix_stale", "fix_jumps", "fix_reanchored", "fix_invalid", "clock_steps",
    "clock_reanchored", "clock_unset", "clock_skew_ms",
    # The bus interest (companion.interest): re-keyings of our state as we crossed a cell,
    # changes of what we listen to, state subscribers now (a gauge), and copies of a
    # state that came through two of them (dropped).
    "bus_cell_changes", "bus_redeclarations", "bus_subscriptions", "bus_duplicates",
    # Streams asked off (--mute-unread-streams): a gauge, since the last link-up.
    "streams_muted",
    # The scenario's [radio] (companion.radio; zero without one): peers' states missing
    # by sequence number and states taken, the sum of their ages (ms, by our clock) at
    # the taking, our own states the radio's queue had no room for, and the peers'
    # states the radio's link draws lost (the rest of radio_lost is the bus's own).
    "radio_lost", "radio_heard", "radio_age_ms_sum", "radio_tx_dropped", "radio_link_lost",
)


class Node:
    def __init__(self, link, bus, controller, settings, swarm_id: str, say=None,
                 print_interval_s: float = 0.0, clock=time.monotonic,
                 output: OutputConfig | None = None, interest: Interest | None = None,
                 mute_unread_streams: bool = False, sortie: SortieGate | None = None):
        """``sortie``: a vehicle started on the ground (companion.sortie): no guidance
        until it is airborne and climbed out, none after its landing time."""
        self.link, self.bus, self.controller = link, bus, controller
        self.sortie = sortie
        self.settings, self.swarm_id, self.clock = settings, swarm_id, clock
        self.sysid = controller.sysid
        self.say = say or (lambda text: None)
        self.print_interval_s = print_interval_s
        self._muted: set[int] = set()
        self.mute_unread = mute_unread_streams
        self.commands = CommandQueue(link.send_command)
        self.counters: Counter = Counter()
        self.latencies_s: deque[float] = deque(maxlen=LATENCY_SAMPLES)
        self.decision: Decision | None = None
        self.last_fix: OwnFix | None = None
        self.own_time_s = 0.0
        self.vehicle: Heartbeat | None = None
        self.seq = 0
        self.status_seq = 0
        self._setpoints_since_up = 0
        self._last_setpoint_s = -1e9
        self._last_offboard_ask_s = -1e9
        # Who ended OFFBOARD: after a gap in our own setpoint stream longer than the
        # vehicle's offboard timeout it was the vehicle's failsafe, and we take it back;
        # otherwise a pilot or a ground station chose another mode, and we leave it.
        self._last_sp_vehicle_s: float | None = None
        self._stream_gap = False
        self._left_offboard = False
        self.released = False
        self.output = output or OutputConfig()
        self.advertises_accel = False      # AUTOPILOT_VERSION's marker, per link-up
        self._next_status_s = self._next_heartbeat_s = self._next_print_s = clock()
        # What we publish and listen to (companion.interest): our leader chain at once,
        # the cells around us from the first fix.
        self.interest = interest or Interest.for_vehicle(
            controller.graph, self.sysid, controller.params.d_n_m, settings.speed_max_mps,
            settings.state_rate_hz, controller.params.leader_weight)
        self.state_gate = StateGate(settings.state_rate_hz, 1.0 / settings.rate_hz)
        self.turn_rate = TurnRate()            # our own, for our state (messages.bus)
        self.bus.listen(self.interest.sysids, self.interest.cells)

    @property
    def mute_unread(self) -> bool:
        """Streams we do not read are asked off (a link of our own: --mute-unread-streams).
        Each one wakes the loop: PX4 and our SITL send ~270 messages/s on an onboard link,
        of which the companion reads ~50. Only then does the link collect their ids."""
        return self.link.unread_ids is not None

    @mute_unread.setter
    def mute_unread(self, on: bool) -> None:
        self.link.unread_ids = set() if on else None

    # -- the loop ---------------------------------------------------------------------
    def run(self, should_stop) -> None:
        while not should_stop():
            self.step(MAX_WAIT_S)

    def step(self, max_wait_s: float) -> None:
        try:
            select.select([self.link], [], [], max_wait_s)
        except InterruptedError:       # a signal: the caller's should_stop decides
            pass
        records = self.link.poll()
        fixes = [r for r in records if isinstance(r, OwnFix)]
        if fixes:
            # Act before draining the bus: the setpoint's latency is what counts, and the
            # peers' states held are at most one turn older (the controller dead-reckons).
            self.counters["own_fix_skipped"] += len(fixes) - 1   # a backlog: only the newest counts
            self._act(fixes[-1])
        self._bus()
        for r in records:
            if isinstance(r, LinkUp):
                self._link_up()
            elif isinstance(r, LinkLost):
                self._link_lost(r)
            elif isinstance(r, Heartbeat):
                self._heartbeat(r)
            elif isinstance(r, CommandAck):
                self.commands.on_ack(r.command, r.result)
            elif isinstance(r, AutopilotVersion):
                if r.accel_setpoints != self.advertises_accel:
                    self.say("vehicle " + ("flies" if r.accel_setpoints else "does not fly")
                             + " acceleration setpoints (AUTOPILOT_VERSION)")
                self.advertises_accel = r.accel_setpoints
        self._periodic(self.clock())

    # -- inputs -----------------------------------------------------------------------
    def _bus(self) -> None:
        states, alive = self.bus.drain(self.own_time_s)
        # States first, then liveliness: a DELETE is the newest news about a peer, and
        # the controller forgets a vanished peer's state (a restarted companion counts
        # seq from 1 again).
        for st in states:
            self.controller.on_state(st)
        for sysid, is_alive in alive:
            if not is_alive and sysid in self.controller.peers:
                self.counters["peers_lost"] += 1
            self.controller.on_liveliness(sysid, is_alive)

    def _link_up(self) -> None:
        self.say(f"autopilot link up ({self.link.url}, peer {self.link.peer})")
        self.commands.clear()
        self._setpoints_since_up = 0
        self.released = False          # a lost link is a failsafe: take the vehicle back
        self._stream_gap = False
        self.link.request_streams(self.commands.submit, self.settings.rate_hz)
        self._muted.clear()            # the autopilot may have restarted with its defaults
        if self.link.unread_ids is not None:
            self.link.unread_ids.clear()
        if self.output.setting == "auto":
            self.advertises_accel = False
            self.commands.submit(mav.MAV_CMD_REQUEST_MESSAGE,
                                 (mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,))

    def _link_lost(self, lost: LinkLost) -> None:
        self.say(f"autopilot link lost: no HEARTBEAT for {lost.silent_s:.1f} s; listening")
        self.commands.clear()
        self._setpoints_since_up = 0
        self.vehicle = None

    def _heartbeat(self, hb: Heartbeat) -> None:
        was = self.vehicle is not None and _in_mode(self.vehicle)
        self.vehicle = hb
        if _in_mode(hb) and not was:
            self.counters["offboard_entries"] += 1
            self._stream_gap = False
            self.say(f"vehicle in {companion_mode_name(hb.autopilot)}")
        elif was and not _in_mode(hb):
            # Judged at the next own fix: only then do we know, on the vehicle's clock,
            # whether our stream had a gap the vehicle's failsafe would act on.
            self._left_offboard = True

    def _act(self, fix: OwnFix) -> None:
        self.last_fix = fix
        time_s = fix.time_utc_s
        self.own_time_s = time_s
        if (self._last_sp_vehicle_s is not None
                and time_s - self._last_sp_vehicle_s > SETPOINT_TIMEOUT_DEFAULT_S):
            self._stream_gap = True    # long enough for the vehicle's offboard failsafe
        if self._left_offboard:
            self._left_offboard = False
            ardupilot = self.vehicle is not None and self.vehicle.autopilot == AUTOPILOT_ARDUPILOT
            if (ardupilot or not self._stream_gap) and not self.released:
                self.released = True
                self.counters["offboard_released"] += 1
                name = companion_mode_name(self.vehicle.autopilot if self.vehicle else 0)
                self.say(f"vehicle left {name} while our setpoints were flowing: someone "
                         f"else chose its mode; not asking for {name} again until the "
                         "autopilot link is re-made")
        if self.sortie is not None and not self.sortie.guiding(time_s, self.link.landed_state,
                                                               fix.alt_m):
            self._publish_state(fix, self.controller.leader_sysid)   # seen, not steering
            return
        decision = self.controller.update(time_s, fix.pos_ned_m, fix.vel_ned_mps,
                                          self.link.pos_sigma_m)
        self.decision = decision
        self.counters["guidance_runs"] += 1
        if self._send_output(decision, fix):
            self.latencies_s.append(time.perf_counter() - fix.rx_perf_s)
            self._setpoints_since_up += 1
            self._last_setpoint_s = self.clock()
            self._last_sp_vehicle_s = time_s
        self._publish_state(fix, decision.leader_sysid)

    def _publish_state(self, fix: OwnFix, leader_sysid: int | None) -> None:
        time_s = fix.time_utc_s
        self.interest.update(fix.pos_ned_m, leader_sysid)
        self.turn_rate.add(time_s, fix.vel_ned_mps)
        # The state at state_rate_hz, whatever the guidance rate: peers dead-reckon it.
        if self.state_gate.due(time_s):
            self.seq = (self.seq + 1) & 0xFFFFFFFF
            (pn, pe, pd), (vn, ve, vd) = fix.pos_ned_m, fix.vel_ned_mps
            state = VehicleState(self.sysid, self.seq, time_s, (float(pn), float(pe), float(pd)),
                                 (float(vn), float(ve), float(vd)), fix.lat_deg, fix.lon_deg,
                                 fix.alt_m, pos_sigma_m=self.link.pos_sigma_m,
                                 turn_rate_rps=self.turn_rate.rate())
            try:
                assert self.interest.cell is not None      # placed by update above
                self.bus.publish_state(state, self.interest.cell)
            except ValueError:         # breaks the bus contract (e.g. clock beyond range)
                self.counters["state_refused"] += 1
        self.bus.listen(self.interest.sysids, self.interest.cells)

    def output_kind(self) -> str:
        """What this vehicle is sent now: "acceleration" or "attitude"."""
        autopilot = self.vehicle.autopilot if self.vehicle is not None else 0
        return resolve_output(self.output.setting, autopilot, self.advertises_accel)

    def _send_output(self, decision: Decision, fix: OwnFix) -> bool:
        if self.output_kind() == ATTITUDE:
            # The fix's own altitude AMSL sets the air density of the attitude law.
            att = self.output.command(decision.accel_ned_mps2, fix.vel_ned_mps, fix.alt_m,
                                      self.link.airspeed_mps)
            return self.link.send_attitude(att.roll_rad, att.pitch_rad, att.throttle)
        return self.link.send_setpoint(decision.accel_ned_mps2)

    # -- by the wall clock ------------------------------------------------------------
    def _periodic(self, now_s: float) -> None:
        lost = self.link.tick()
        if lost is not None:
            self._link_lost(lost)
        if self.link.up and self.link.unread_ids:
            self.link.mute_unread_streams(self.commands.submit, self._muted)
            self.counters["streams_muted"] = len(self._muted)
        self._maybe_offboard(now_s)
        self.commands.tick(now_s)
        if now_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = now_s + HEARTBEAT_INTERVAL_S
            self.link.send_heartbeat()
        if now_s >= self._next_status_s:
            self._next_status_s = now_s + STATUS_INTERVAL_S
            self.bus.publish_status(self.status())
        if self.print_interval_s > 0 and now_s >= self._next_print_s:
            self._next_print_s = now_s + self.print_interval_s
            self.say(self.status_line())

    def _maybe_offboard(self, now_s: float) -> None:
        hb = self.vehicle
        if (hb is None or _in_mode(hb) or not self.link.up or self.released
                or self._left_offboard):   # who ended OFFBOARD is judged at the next fix
            return
        if self._setpoints_since_up < OFFBOARD_MIN_SETPOINTS \
                or now_s - self._last_setpoint_s > SETPOINT_LIVE_S:
            return
        if self.commands.pending(mav.MAV_CMD_DO_SET_MODE) \
                or now_s - self._last_offboard_ask_s < OFFBOARD_RETRY_S:
            return
        self._last_offboard_ask_s = now_s
        self.counters["offboard_requests"] += 1
        self.commands.submit(mav.MAV_CMD_DO_SET_MODE, companion_mode_request(hb.autopilot, hb.armed))

    # -- what we tell people ----------------------------------------------------------
    def all_counters(self) -> dict[str, int]:
        merged: Counter[str] = Counter()
        for c in (self.link.counters, self.link.fix.counters, self.bus.counters,
                  self.commands.counters, self.counters):
            merged.update(c)
        merged.update(asdict(self.controller.counters))
        merged["link_up"] = int(self.link.up)
        merged["bus_signed"] = int(self.bus.signer is not None)
        merged["clock_skew_ms"] = self.link.fix.skew_ms
        in_offboard = self.vehicle is not None and _in_mode(self.vehicle)
        merged["in_offboard"] = 1 if in_offboard else (2 if self.released else 0)
        return {k: int(merged.get(k, 0)) for k in STATUS_COUNTERS}

    def status(self) -> VehicleStatus:
        self.status_seq = (self.status_seq + 1) & 0xFFFFFFFF
        d = self.decision
        role = ROLE_MAIN_LEADER if self.controller.is_main_leader else ROLE_FOLLOWER
        mags, total = (0.0, 0.0, 0.0, 0.0), 0.0
        leader = None
        if d is not None:
            role, leader = d.role, d.leader_sysid
            total = _norm(d.accel_ned_mps2)
            if d.guidance is not None:
                b = d.guidance.behaviours_mps2
                mags = (_norm(b[0]), _norm(b[1]), _norm(b[2]), _norm(b[3]))
        return VehicleStatus(self.sysid, self.status_seq, self.own_time_s, role, leader,
                             mags, total, self.all_counters(), self.link.fix.state)

    def latency_summary(self) -> str:
        """Own fix read -> setpoint sent, inside this process (median, p99)."""
        if not self.latencies_s:
            return "no setpoints sent"
        us = np.sort(np.array(self.latencies_s)) * 1e6
        return (f"fix->setpoint latency median {us[len(us) // 2]:.0f} us, "
                f"p99 {us[min(len(us) - 1, int(0.99 * len(us)))]:.0f} us over {len(us)}")

    def status_line(self) -> str:
        c = self.all_counters()
        d = self.decision
        name = companion_mode_name(self.vehicle.autopilot if self.vehicle else 0)
        mode = {1: f"{name} ({self.output_kind()})", 2: "released (mode chosen elsewhere)"}.get(
            c["in_offboard"], "link up" if c["link_up"] else "no link")
        if d is None:
            what = "no own state yet"
        elif d.leader_sysid is not None:
            what = f"following {d.leader_sysid}"
        else:
            what = "main leader" if self.controller.is_main_leader else "holding (no live leader)"
        a = _norm(d.accel_ned_mps2) if d is not None else 0.0
        fix = self.link.fix.state
        what = what if fix == "ok" else f"{what}; own fix refused: {fix}"
        return (f"t={self.own_time_s:.3f} UTC {mode}, {what}, |a|={a:.2f} m/s^2, "
                f"setpoints {c['setpoints_tx']}, states tx {c['state_tx']} rx {c['state_rx']} "
                f"dropped {c['bus_dropped']}, mav bad {c['mav_bad']}"
                f"{'' if c['bus_signed'] else ', bus UNSIGNED'}")


# Commands that change a vehicle's mode: never sent for a leader its autopilot flies.
MODE_COMMANDS = frozenset({mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_DO_SET_STANDARD_MODE,
                           mav.MAV_CMD_MISSION_START, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                           mav.MAV_CMD_NAV_LOITER_UNLIM, mav.MAV_CMD_DO_REPOSITION})


class _ObservingLink:
    """An AutopilotLink with its steering half cut off: no send_setpoint, no
    send_attitude (AttributeError), and mode commands refused and counted. Everything
    else (poll, tick, HEARTBEAT, stream requests) is the link's own."""

    _CUT = frozenset({"send_setpoint", "send_attitude"})

    def __init__(self, link):
        object.__setattr__(self, "_link", link)

    def __getattr__(self, name: str):
        if name in self._CUT:
            raise AttributeError(f"{name}: a leader flown by its autopilot is sent nothing")
        return getattr(self._link, name)

    def __setattr__(self, name: str, value) -> None:
        setattr(self._link, name, value)

    def fileno(self) -> int:
        return self._link.fileno()

    def send_command(self, command: int, params: tuple[float, ...], confirmation: int = 0) -> bool:
        if command in MODE_COMMANDS:
            self._link.counters["mode_commands_refused"] += 1
            return False
        return self._link.send_command(command, params, confirmation)


class AutopilotLeaderNode(Node):
    """The main leader of a ``[trajectory] kind = "autopilot"`` scenario: its own
    autopilot flies it (a mission in AUTO, RTL, LOITER, a pilot), whatever it does. The
    companion publishes its state, from its own fix, and its status, and nothing goes
    to the vehicle but its HEARTBEAT and stream requests: the link it holds has no
    setpoint path (``_ObservingLink``) and it never asks for a mode. Its followers take
    it as any leader, by its state on the bus."""

    def __init__(self, link, bus, controller, settings, swarm_id: str, say=None,
                 print_interval_s: float = 0.0, clock=time.monotonic,
                 output: OutputConfig | None = None, interest: Interest | None = None,
                 mute_unread_streams: bool = False, sortie: SortieGate | None = None):
        # ``sortie`` is always None here (CompanionScenario.sortie_gate): nothing to gate.
        if not controller.is_main_leader:
            raise ValueError(f"{controller.node.name}: only the main leader is flown by its "
                             "autopilot")
        super().__init__(_ObservingLink(link), bus, controller, settings, swarm_id, say,
                         print_interval_s, clock, output, interest, mute_unread_streams)

    def _act(self, fix: OwnFix) -> None:
        self.last_fix = fix
        self.own_time_s = fix.time_utc_s
        self._publish_state(fix, None)

    def _maybe_offboard(self, now_s: float) -> None:
        return                          # the vehicle's mode is its own (and its pilot's)

    def _heartbeat(self, hb: Heartbeat) -> None:
        self.vehicle = hb               # no OFFBOARD bookkeeping: we never ask for it

    def status_line(self) -> str:
        c = self.all_counters()
        fix = self.link.fix.state
        return (f"t={self.own_time_s:.3f} UTC {'link up' if c['link_up'] else 'no link'}, "
                f"main leader flown by its autopilot (mode {self._mode_text()}), "
                f"setpoints {c['setpoints_tx']}, states tx {c['state_tx']} rx {c['state_rx']}"
                f"{'' if fix == 'ok' else f'; own fix refused: {fix}'}"
                f"{'' if c['bus_signed'] else ', bus UNSIGNED'}")

    def _mode_text(self) -> str:
        hb = self.vehicle
        if hb is None:
            return "unknown"
        if hb.autopilot == AUTOPILOT_ARDUPILOT:
            return ARDUPLANE_MODES.get(hb.custom_mode, str(hb.custom_mode))
        return f"{hb.mode.main_mode}/{hb.mode.sub_mode}"


def node_class(scenario, sysid: int) -> type[Node]:
    """The loop vehicle ``sysid`` of ``scenario`` runs: AutopilotLeaderNode for a main
    leader its autopilot flies, else Node."""
    return AutopilotLeaderNode if scenario.flown_by_autopilot(sysid) else Node


def _in_mode(hb: Heartbeat) -> bool:
    return in_companion_mode(hb.autopilot, hb.custom_mode)


def _norm(v) -> float:
    x = math.sqrt(float(np.dot(v, v)))
    return x if math.isfinite(x) else 0.0
