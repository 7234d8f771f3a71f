"""Lockstep: a whole scenario in one process, no network, deterministic.

The same objects as a distributed run: the SITL's Fleet (plant + BTT autopilot) and one
FormationController per vehicle. Each guidance tick (rate_hz, 50 by default) every
vehicle "publishes" its state at the state rate, and the bus model hands it at once to
the others whose interest it matches, unless a fault drops or delays it
(swarm.run.lockstep_models), every controller decides, its setpoint goes
to the vehicle's own mode logic (sitl.vehicle_logic, as in the SITL: OFFBOARD falls
back to HOLD when setpoints stop), and the fleet steps one tick. The vehicles fly
their companion mode from t = 0: OFFBOARD on a px4 vehicle, GUIDED on an ardupilot one
(``firmware`` per vehicle). Each vehicle gets its output kind (companion.attitude:
``output``, ``auto`` resolved as the companion resolves it against our SITL, whose px4
personality advertises acceleration setpoints): an acceleration through
``VehicleControl.take_accel`` or an attitude, by the companion's own attitude law,
through ``VehicleControl.take_attitude``, the entry points the endpoint uses.
Telemetry goes to one .tlog per vehicle, built by the SITL's own message builders, so
the report reads both modes' logs the same way.

Frames and clocks, as in a distributed run: each vehicle has the SITL's own origin and
boot clock (sitl.scenario_file), and what a controller sees of its own vehicle, and
what it publishes, is that vehicle's GLOBAL_POSITION_INT and SYSTEM_TIME (the SITL's
builders) through companion.fix, the companion's own path: WGS-84 to the scenario frame,
1e-7 deg and cm/s quantisation, UTC from SYSTEM_TIME. Simulated UTC is LOCKSTEP_EPOCH_US
plus simulated time; the main leader's virtual leader starts at that epoch.

Field conditions (sitl.field, docs/sitl.md), the SITL's own objects: each tick the
navigation errors are stepped from the plant before the fixes are built, so every
GLOBAL_POSITION_INT (the fix path above, and the tlogs) is the EKF's estimate, and the
scenario's wind is set in the plant before each step; where they are modelled the tlogs
also carry the truth (SIM_STATE) and the receiver's fixes (GPS_RAW_INT). An ``ideal``
scenario in still air logs exactly what it did before the model existed.

At scale (docs/design.md, "Lockstep at scale"): with no faults and no bus model every
controller holds the same states (each vehicle's latest at the state rate; the interest
filter drops only peers too far to change a command), so
swarm.kernels.compiled_controllers decides them all together, compiled from the
controller's own law (``compiled_refusal`` says when it cannot); the GLOBAL_POSITION_INT
fields every fix is placed from are computed for all vehicles at once, bit for bit the
builder's; and a child (swarm.children) builds and writes the tlogs
(swarm.run.lockstep_tlogs).

Over 400 lines: the tick's steps share the runner's state (fleet, fixes, controllers,
logs); its models, tlogs and compiled kernels are their own modules.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.attitude import ATTITUDE, resolve_output
from companion.fix import FixSupervisor
from companion.path_slot import TurnRate
from messages import run_folder
from messages.bus import VehicleState
from messages.config import ConfigError
from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
from sitl import fix_kernels
from sitl.airframe import load_airframe
from sitl.autopilot import load_autopilot
from sitl.field import Field, FieldParams
from sitl.fleet import Commands, Fleet, InitialCondition
from sitl.modes import Mode
from sitl.params import param_table_for
from sitl.scenario_file import apply_params
from sitl.telemetry import FleetRows
from sitl.vehicle_logic import PX4, VehicleControl
from swarm.kernels.compiled_controllers import CompiledControllers, unsupported
from swarm.run.lockstep_models import BusModel, CompanionModel, InterestModel
from swarm.run.lockstep_sortie import LockstepSortie
from swarm.run.lockstep_tlogs import (
    FIELD_LOG_STREAMS,
    LOCKSTEP_EPOCH_US,
    LOG_STREAMS,
    METRIC_FIELD_STREAMS,
    METRIC_STREAMS,
    Reported,
    Tlogs,
    field_arrays,
)
from swarm.run.mission_client import RTL, set_mode_in_process, start_mission_in_process
from swarm.scenario.faults import JOURNAL, BusDrop, BusLatency, GpsGlitch, LeaderRtl
from swarm.scenario.file import Scenario

SYSTEM_TIME_EVERY_S = 1.0     # what the companion asks of its autopilot (companion.link)


@dataclass
class LockstepResult:
    out_dir: Path | None
    sim_s: float
    wall_s: float
    ticks: int
    # With out_dir None: each vehicle's log in memory (METRIC_STREAMS only), sysid -> bytes.
    logs: dict[int, bytes] | None = None


def run_lockstep(scenario: Scenario, out_dir: Path | None, duration_s: float | None = None,
                 progress=None, bus=None, compiled: bool | None = None,
                 observe=None, started=None) -> LockstepResult:
    """Fly the scenario; write vehicle_<sysid>.tlog files (and, with faults, faults.json)
    into out_dir.

    The scenario's [[faults]] are applied by swarm.run.lockstep_models. ``bus`` (optional)
    replaces the bus model: ``deliver(sender_index, receiver_index, state, time_s) ->
    list[VehicleState]`` returns what arrives now (state None: nothing sent this tick).
    ``progress(time_s, fleet)`` is called about once a simulated second. ``compiled``:
    None decides the controllers together, compiled, where ``compiled_refusal`` allows it,
    False always one by one (the two agree bit for bit: tests/test_compiled_controllers.py).
    ``observe(time_s, fleet, modes)`` is called every tick (the watch page's lockstep feed,
    swarm.watch.feeds: ``run --lockstep --watch``).
    ``started()`` is called once the run is set up (its log writer on its way from the
    fork server) and before the first tick: the launcher starts its figure painter and
    freezes its heap there, when the run is about to keep this core busy.
    ``out_dir`` None: nothing is written; the logs the metrics read are kept in memory
    (``LockstepResult.logs``, METRIC_STREAMS), packed in this process.
    """
    t0 = time.perf_counter()
    if scenario.companion.radio is not None:
        # Its budget and its queue live in the companions' bus sessions; a lockstep run
        # has none. Its loss and latency alone are the bus_drop and bus_latency faults.
        raise ConfigError(f"{scenario.path}: radio.class = {scenario.companion.radio.kind!r}: "
                          "the radio is modelled in distributed runs only (expected no "
                          "[radio] table with --lockstep; its loss and latency are the "
                          "bus_drop and bus_latency faults there)")
    duration = scenario.duration_s if duration_s is None else duration_s
    run = _Lockstep(scenario, out_dir, bus, compiled)
    if started is not None:
        started()
    dt = 1.0 / scenario.rate_hz
    n_ticks = int(round(duration / dt))
    per_second = int(round(scenario.rate_hz))
    try:
        for k in range(n_ticks + 1):
            run.tick(k)
            if observe is not None:
                observe(run.fleet.time_s, run.fleet, run.cmd.mode)
            if progress is not None and k % per_second == 0:
                progress(run.fleet.time_s, run.fleet)
            if k < n_ticks:
                run.advance(dt)
    finally:
        run.close()
    if run.sortie is not None and out_dir is not None:
        run.sortie.write(out_dir)
    if scenario.fault_plan and out_dir is not None:
        _write_journal(out_dir, scenario.fault_plan, run.journal, run.bus, run.comps,
                       run.controllers, run.fleet, run.fixes)
    return LockstepResult(out_dir, run.fleet.time_s, time.perf_counter() - t0, n_ticks,
                          run.logs.memory())


class _Lockstep:
    """The objects of one lockstep run and its per-tick steps, in the order a tick runs
    them: publish every state, deliver and decide, the vehicles' watchdogs, the log."""

    def __init__(self, scenario: Scenario, out_dir: Path | None, bus,
                 compiled: bool | None = None):
        spec = scenario.sitl
        autopilot = load_autopilot(DEFAULT_AUTOPILOT)
        self.fleet = Fleet(load_airframe(DEFAULT_AIRFRAME), autopilot,
                           [InitialCondition(v.pos_ned_m, v.speed_mps, v.heading_rad,
                                             on_ground=v.on_ground)
                            for v in spec.vehicles], origin_alt_m=spec.origin.alt_amsl_m)
        self.cmd = Commands.for_fleet(self.fleet)
        self.cmd.mode[:] = Mode.OFFBOARD
        for i, v in enumerate(spec.vehicles):
            if v.on_ground:       # at rest, disarmed, in hold as the SITL boots it
                self.cmd.mode[i], self.cmd.armed[i] = Mode.HOLD, False
        self.sysids = scenario.sysids
        n = len(self.sysids)
        self.controllers = [scenario.companion.controller(s) for s in self.sysids]
        for ctrl in self.controllers:
            ctrl.start_utc_s = LOCKSTEP_EPOCH_US / 1e6      # the formation engages at t = 0
        self.fixes = [FixSupervisor(scenario.companion.origin) for _ in self.sysids]
        self.frames = [(v.local_origin_ned_m(spec.shared_frame),
                        int(round(v.boot_age_s(spec.shared_frame) * 1e6))) for v in spec.vehicles]
        self.boot_offsets_us = [boot for _, boot in self.frames]
        self._boot_offsets = np.array(self.boot_offsets_us, np.int64)
        self._everyone = np.ones(n, bool)           # has_fix on a tick when all have one
        self._everyone.flags.writeable = False
        self._all_rows = list(range(n))
        self.own: list = [None] * n                 # each vehicle's placed fix this tick
        self.turn_rates = [TurnRate() for _ in range(n)]    # each one's, for its states
        self._placed: tuple = ()                    # _place's (pos, vel) rows of them
        self._next_clock_s = 0.0
        plan = scenario.fault_plan
        if bus is None and plan.of(BusDrop, BusLatency):
            bus = BusModel(plan, self.sysids)
        self.bus = bus
        self.interest = InterestModel(scenario.companion, self.sysids, self.controllers,
                                      1.0 / scenario.rate_hz)
        self.comps = CompanionModel(plan, self.sysids, scenario.companion.settings.liveliness_lease_s)
        # Field conditions (sitl.field), the SITL's own: errors on what each vehicle
        # reports, the scenario's wind in the plant; truth logged beside (SIM_STATE).
        self.field = Field(spec.field, self.sysids)
        if out_dir is not None:
            self.field.write(out_dir)
        self.glitches = plan.of(GpsGlitch)
        self._glitch_on: dict[int, bool] = {}
        self.truth = not self.field.ideal or bool(self.glitches)
        # The SITL's own parameter tables, so the watchdog reads COM_OF_LOSS_T (px4) or
        # GUIDED_TIMEOUT (ardupilot) as it does there.
        firmwares = [v.firmware or PX4 for v in spec.vehicles]
        tables = [param_table_for(fw, autopilot) for fw in firmwares]
        for i, (table, v) in enumerate(zip(tables, spec.vehicles)):
            table.attach(FieldParams(self.field, i, spec.origin))   # SIM_*, as in the SITL
            apply_params(table, v)         # [[vehicles]] params, as the SITL sets them
            if table.autopilot is not autopilot:
                self.fleet.set_params(i, table.autopilot)
        self.vehicles = [VehicleControl(self.fleet, self.cmd, i, table, fw, origin=spec.origin,
                                        home_ned_m=v.home_ned_m, sysid=v.sysid)
                         for i, (table, fw, v) in enumerate(zip(tables, firmwares, spec.vehicles))]
        # A main leader its own autopilot flies (kind = "autopilot") has no companion
        # controller deciding for it: it boots in hold, as the SITL boots, and flies its
        # mission in AUTO from t = 0 if the scenario gives one.
        self.flown = [scenario.companion.flown_by_autopilot(s) for s in self.sysids]
        rtl = plan.of(LeaderRtl)
        self.rtl_at_s: float | None = rtl[0].at_s if rtl else None
        grounded = [v.on_ground for v in spec.vehicles]
        for i, vc in enumerate(self.vehicles):
            if grounded[i]:      # the ground station flies its sortie (swarm.run.lockstep_sortie)
                continue
            if self.flown[i]:
                self.cmd.mode[i] = Mode.HOLD
                if scenario.mission is not None:
                    start_mission_in_process(vc, scenario.mission, 0.0)
            elif not vc.in_companion_mode:   # px4: OFFBOARD already (cmd.mode); ardupilot: GUIDED
                vc.enter_companion_mode(0.0)
        self.sortie = LockstepSortie(scenario, self.vehicles, self.flown) \
            if scenario.sortie else None
        self.outputs = [scenario.companion.output_for(s) for s in self.sysids]
        self.output_kinds = [resolve_output(o.setting, vc.autopilot, vc.firmware == PX4)
                             for o, vc in zip(self.outputs, self.vehicles)]
        self.homes = [v.home_ned_m for v in spec.vehicles]
        self.origin = spec.origin
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            log_streams = LOG_STREAMS + (FIELD_LOG_STREAMS if self.truth else ())
        else:
            log_streams = METRIC_STREAMS + (METRIC_FIELD_STREAMS if self.truth else ())
        self.every = {b: max(1, int(round(scenario.rate_hz / hz))) for b, hz in log_streams}
        paths = [None if out_dir is None else out_dir / run_folder.tlog_name(s) for s in self.sysids]
        self.logs = Tlogs(paths, self.sysids, self.homes, self.origin, self.every, self.frames)
        self.modes = [int(m) for m in self.cmd.mode]
        self.journal: dict = {"mode_changes": [], "setpoints_lost": 0, "setpoints_refused": 0}
        self.was_up = [True] * n
        refusal = compiled_refusal(scenario, self.controllers, self.output_kinds, self.bus)
        self.compiled = CompiledControllers(self.controllers) \
            if refusal is None and compiled is not False else None

    def tick(self, k: int) -> None:
        t = self.fleet.time_s
        self._place(t)
        if self.sortie is not None:
            self.sortie.tick(t)
        if self.compiled is not None:
            self._command_compiled(t)
        else:
            published = self._publish(k, t)
            lost_tokens = self.comps.tokens_lost(t)
            for i, ctrl in enumerate(self.controllers):
                if self.comps.alive(i, t):
                    self._deliver(i, ctrl, published, lost_tokens, t)
                    if not self.flown[i]:        # its companion sends nothing
                        self._command(i, ctrl, t)
        self._leader_rtl(t)
        self._watchdogs(t)
        if any(k % n == 0 for n in self.every.values()):
            self.logs.write(k, t, self._reported(), self.cmd,
                            [(vc.autopilot, vc.custom_mode, vc.crashed) for vc in self.vehicles],
                            field_arrays(self.field, self.fleet) if self.truth else None)

    def _place(self, t: float) -> None:
        """Each vehicle's own fix as its companion gets it: the SITL's GLOBAL_POSITION_INT
        (and SYSTEM_TIME once a second) through companion.fix. None where it refuses."""
        self._glitches(t)
        self.field.after_step(self.fleet)
        # Who reports the plant's own state, for this tick's readers (_pos_sigma): the
        # property builds its array at every call, 5 % of a field run's time.
        self._through = self.field.nav.passthrough
        clock = t >= self._next_clock_s - 1e-9
        if clock:
            self._next_clock_s += SYSTEM_TIME_EVERY_S
            now = FleetRows(self.fleet, self.cmd, LOCKSTEP_EPOCH_US, self.homes,
                            [o for o, _ in self.frames], self._boot_offsets, self.sysids,
                            [vc.autopilot for vc in self.vehicles])
            unix_us, boot_ms = now.unix_us.tolist(), now.boot_ms.tolist()
        # GLOBAL_POSITION_INT's fields for every vehicle at once, as its builder makes them
        # (bit for bit sitl.telemetry_rows.global_position_int), and placed in the scenario
        # frame, bit for bit what each companion.fix would work out from them itself
        # (every supervisor has the scenario's origin): sitl.fix_kernels, compiled.
        fields, pos, vel, lat, lon, alt = fix_kernels.fleet_fixes(
            self._reported(), self.origin, self._boot_offsets, self.fixes[0].origin)
        rows = fields.tolist()
        self._placed = pos, vel            # the fixes' arrays are these rows (_command_compiled)
        pos_l, vel_l = list(pos), list(vel)
        lat_l, lon_l, alt_l = lat.tolist(), lon.tolist(), alt.tolist()
        for i, sup in enumerate(self.fixes):
            if clock:       # SYSTEM_TIME's fields
                sup.on_system_time(unix_us[i], boot_ms[i], unix_us[i] / 1e6)
            boot, la, lo, al, vx, vy, vz = rows[i]
            fix = self.own[i] = sup.on_global_position(boot, la, lo, al, vx, vy, vz, t, placed=(
                pos_l[i], vel_l[i], lat_l[i], lon_l[i], alt_l[i]))
            if fix is not None:       # as companion.node does with every fix it places
                self.turn_rates[i].add(fix.time_utc_s, vel_l[i])

    def _pos_sigma(self, i: int) -> float:
        """What companion i reads of its receiver's accuracy, as companion.link does from
        GPS_RAW_INT: h_acc / sqrt 2 with a 3D fix, else 0 (the ideal class reports none)."""
        nav = self.field.nav
        if not self.field.modelled or self._through[i] or nav.fix_type(i) < 3:
            return 0.0
        return round(nav.classes[i].h_acc_m * 1000.0) / 1000.0 / math.sqrt(2.0)

    def _glitches(self, t: float) -> None:
        """gps_glitch faults: each vehicle's SITL glitch on for its window (sitl.field)."""
        for f in self.glitches:
            on = f.holds(t)
            if on != self._glitch_on.get(id(f), False):
                self._glitch_on[id(f)] = on
                self.field.nav.set_glitch(self.sysids.index(f.sysid),
                                          f.offset_ned_m if on else (0.0, 0.0, 0.0))

    def _reported(self):
        """The fleet as its vehicles report it: the EKF's position and velocity where
        the navigation errors are modelled (sitl.field), else the fleet itself."""
        if not self.field.modelled:
            return self.fleet
        return Reported(self.fleet, self.field.nav.est_pos, self.field.nav.est_vel)

    def advance(self, dt: float) -> None:
        self.field.before_step(self.fleet, dt)
        self.fleet.step(self.cmd, dt)

    def close(self) -> None:
        self.logs.close()

    def _publish(self, k: int, t: float) -> list[VehicleState | None]:
        """Every running companion's state this tick (None where none is sent)."""
        published: list[VehicleState | None] = []
        for i, s in enumerate(self.sysids):
            fix = self.own[i]
            if not self.comps.running(i, t) or fix is None or not self.interest.publishes(i, fix):
                published.append(None)
                continue
            # As the bus codec hands states over, plain floats: the controllers' per-peer
            # arithmetic on numpy scalars cost a third of a 101-vehicle run.
            st = VehicleState(s, k + 1, fix.time_utc_s, tuple(fix.pos_ned_m.tolist()),
                              tuple(fix.vel_ned_mps.tolist()), fix.lat_deg, fix.lon_deg, fix.alt_m,
                              True, self._pos_sigma(i), self.turn_rates[i].rate())
            published.append(self.comps.publish(i, st, t))
        return published

    def _deliver(self, i: int, ctrl, published, lost_tokens, t: float) -> None:
        """What the bus model hands controller i now: peers' states and lost tokens."""
        for j, st in enumerate(published):
            if j == i:
                continue
            if st is not None and not self.interest.wants(i, j):
                st = None                      # not subscribed: Zenoh never sends it
            if self.bus is None:
                arrived = [] if st is None else [st]
            else:
                arrived = self.bus.deliver(j, i, st, t)
            for a in arrived:
                ctrl.on_state(a)
        for s in lost_tokens:
            if s != ctrl.sysid:
                ctrl.on_liveliness(s, False)

    def _command(self, i: int, ctrl, t: float) -> None:
        """Controller i decides on its placed fix; its setpoint reaches the vehicle if the
        link is up (no fix placed: no guidance, no setpoint, as in the companion)."""
        up = self.comps.link_up(i, t)
        if up and not self.was_up[i]:
            self.comps.link_lost(i)
        self.was_up[i] = up
        if not up:
            self.journal["setpoints_lost"] += 1
            return
        fix = self.own[i]
        if fix is None:
            return
        if self.sortie is not None and not self.sortie.guiding(i, t, fix):
            return                # on the ground, taking off, or released for its landing
        a = ctrl.update(fix.time_utc_s, fix.pos_ned_m, fix.vel_ned_mps,
                        self._pos_sigma(i)).accel_ned_mps2
        vc = self.vehicles[i]
        if self.output_kinds[i] == ATTITUDE:
            att = self.outputs[i].command(a, fix.vel_ned_mps,
                                          self.origin.alt_amsl_m - fix.pos_ned_m[2],
                                          float(self.fleet.airspeed_mps[i]))   # its VFR_HUD
            refused = vc.take_attitude(att.roll_rad, att.pitch_rad, att.throttle, t)
        else:
            refused = vc.take_accel(a, t)
        if refused is not None:
            self.journal["setpoints_refused"] += 1
        self.comps.setpoint_sent(i, self.vehicles[i], t)
        if self.sortie is not None:
            self.sortie.sent(i, t)

    def _command_compiled(self, t: float) -> None:
        """_publish, _deliver and _command for every vehicle at once (swarm.kernels.compiled_controllers):
        with no faults and no bus model every controller holds the same states, every
        companion runs and every link is up."""
        own = self.own
        fixed = [f is not None for f in own]
        if all(fixed):      # as on most ticks: the placed rows are the fixes' arrays
            has_fix, taking = self._everyone, self._all_rows
            time_utc = np.array([f.time_utc_s for f in own])
            pos, vel = (a.copy() for a in self._placed)
        else:
            if not any(fixed):
                return
            has_fix = np.array(fixed)
            taking = np.flatnonzero(has_fix).tolist()
            placed = [f for f in own if f is not None]
            time_utc = np.zeros(len(own))
            pos, vel = np.zeros((len(own), 3)), np.zeros((len(own), 3))
            time_utc[has_fix] = [f.time_utc_s for f in placed]
            pos[has_fix] = [f.pos_ned_m for f in placed]
            vel[has_fix] = [f.vel_ned_mps for f in placed]
        assert self.compiled is not None
        # The states that go out this tick (the state rate): the compiled controllers' peers are these.
        # Who hears whom needs no model here: every peer within the interest radius is
        # heard, and the ones beyond it change no command (companion.interest).
        shares = np.array([f is not None and self.interest.state_due(i, f) for i, f in enumerate(own)])
        # As lists of floats: take_accel's checks read every element (same values).
        turn = np.array([self.turn_rates[i].rate() if shares[i] else 0.0 for i in range(len(own))])
        accel = self.compiled.decide(has_fix, time_utc, pos, vel, shares, turn).tolist()
        for i in taking:
            vc = self.vehicles[i]
            if vc.take_accel(accel[i], t) is not None:
                self.journal["setpoints_refused"] += 1
            self.comps.setpoint_sent(i, vc, t)

    def _leader_rtl(self, t: float) -> None:
        """The leader_rtl fault: the ground station's DO_SET_MODE RTL, once, at its time."""
        if self.rtl_at_s is not None and t >= self.rtl_at_s - 1e-9:
            self.rtl_at_s = None
            main = self.flown.index(True)
            set_mode_in_process(self.vehicles[main], RTL, t)
            self.journal["mode_changes"].append([round(t, 3), self.sysids[main], "RTL (leader_rtl)"])

    def _watchdogs(self, t: float) -> None:
        """The vehicles' offboard-loss watchdogs; mode changes go to the journal."""
        for vc in self.vehicles:
            vc.tick(t)
        modes = self.cmd.mode.tolist()     # one read of the modes, not one a vehicle
        if modes != self.modes:
            for i, mode in enumerate(modes):
                if mode != self.modes[i]:
                    self.modes[i] = mode
                    self.journal["mode_changes"].append([round(t, 3), self.sysids[i],
                                                         Mode(mode).name])


def compiled_refusal(scenario: Scenario, controllers, output_kinds, bus) -> str | None:
    """Why this run's controllers are decided one by one (None: together, compiled): that
    assumes every controller hears every state at once and flies acceleration."""
    if scenario.fault_plan:
        return "faults"
    if scenario.sortie:
        return "a sortie (ground starts)"
    if bus is not None:
        return "a bus model"
    if ATTITUDE in output_kinds:
        return "attitude output"
    return unsupported(controllers)


def _write_journal(out_dir, plan, journal, bus, comps, controllers, fleet, fixes=()) -> None:
    """faults.json: what the faults did, for the report (swarm.report.run_report reads it)."""
    refused = {c.node.name: {"states_stale": c.counters.states_stale,
                             "states_ignored": c.counters.states_ignored,
                             "states_accepted": c.counters.states_accepted,
                             "leader_switches": c.counters.leader_switches,
                             "holds": c.counters.holds} for c in controllers}
    doc = {"mode": "lockstep", "events": plan.events(),
           "bus": dict(getattr(bus, "counters", {}) or {}),
           "companions": dict(comps.counters), "controllers": refused,
           "setpoints_lost": journal["setpoints_lost"],
           "setpoints_refused_by_vehicles": int(fleet.rejected_commands)
                                            + journal["setpoints_refused"],
           "mode_changes": journal["mode_changes"],
           # Each companion's own fix supervision (companion.fix): jumps refused, ...
           "fixes": {c.node.name: dict(sup.counters) for c, sup in zip(controllers, fixes)
                     if sup.counters}}
    (out_dir / JOURNAL).write_text(json.dumps(doc, indent=2) + "\n")
