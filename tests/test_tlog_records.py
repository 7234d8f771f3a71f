"""swarm.kernels.tlog_records: the lockstep tlogs' records are the SITL's own frames of the same
state (sitl.telemetry's rows, packed by pymavlink for a log: seq 0, unsigned), in
every mode, mission and RTL (NAV) included, for values the telemetry cleans or clamps;
POSITION_TARGET_LOCAL_NED carries the setpoint in force, worked out by hand; and one
flight of a SITL host through every mode, a mission and RTL logs what the lockstep's
writer logs of the same instants."""
from __future__ import annotations

import math
import socket
from types import SimpleNamespace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav
from repo_support import REPO

from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
from messages.mavlink_profile import AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4, SETPOINT_TYPE_MASK
from sitl import telemetry
from sitl.airframe import load_airframe
from sitl.autopilot import load_autopilot
from sitl.launch import LinkOptions, build_host
from sitl.modes import Mode
from sitl.scenario_file import DEFAULT_ORIGIN, ScenarioSpec, VehicleSpec
from sitl.streams import Geo
from sitl.telemetry_rows import FIELDS, HOLD_TARGET_MASK
from sitl.tlog import TlogWriter
from swarm.kernels import tlog_records
from swarm.run import lockstep_tlogs
from swarm.run.mission_client import RTL, set_mode_in_process, start_mission_in_process
from swarm.scenario.mission_file import load_mission

EPOCH_US = 1_767_225_600_000_000
ORIGIN = Geo(47.397742, 8.545594, 488.0)
MODES = list(Mode)


def _tick(rng, n, t, truth):
    fleet = dict(
        time_s=t, pos_ned_m=np.column_stack([rng.uniform(-3e3, 3e3, (n, 2)), rng.uniform(-500, 0, n)]),
        vel_ned_mps=rng.normal(0, 20, (n, 3)), euler_rad=rng.uniform(-7, 7, (n, 3)),
        quat_wxyz=rng.normal(size=(n, 4)), rates_body_rps=rng.normal(0, 1, (n, 3)),
        airspeed_mps=rng.uniform(10, 20, n), throttle=rng.uniform(-0.2, 1.2, n))
    # Every mode on some vehicle, mission and RTL (NAV) included.
    cmd = dict(mode=np.array([MODES[(i + int(t)) % len(MODES)] for i in range(n)], np.int8),
               armed=np.ones(n, bool), accel_ned_mps2=rng.normal(0, 3, (n, 3)),
               hold_alt_m=rng.uniform(400, 700, n), hold_speed_mps=rng.uniform(12, 18, n),
               attitude=rng.uniform(-0.5, 0.5, (n, 3)))
    fleet["pos_ned_m"][0] = [np.nan, 1e12, -100.0]
    fleet["vel_ned_mps"][1] = [400.0, -np.inf, -0.0]
    fleet["throttle"][:4] = [-0.0, 0.0, 1.0, np.nan]
    fleet["euler_rad"][2] = [-0.0, 0.0, -1e-300]
    if truth:
        fleet |= dict(true_pos=fleet["pos_ned_m"] + rng.normal(0, 2, (n, 3)),
                      true_vel=fleet["vel_ned_mps"] + 0.1, accel_body_mps2=rng.normal(0, 5, (n, 3)),
                      wind_ned_mps=np.zeros((n, 3)), gnss=np.zeros((n, 13)))
        g = fleet["gnss"]
        g[:, 0], g[:, 1], g[:, 2:5], g[:, 5:8] = 3, 0.12, fleet["pos_ned_m"] + 1.0, 3.0
        g[:, 8:] = [12, 0.8, 1.7, 2.5, 0.2]
        g[0::3] = np.nan
        g[0, 0] = 0.0
    personalities = [(AUTOPILOT_PX4 if i % 2 else AUTOPILOT_ARDUPILOT, 1000 + i) for i in range(n)]
    return fleet, cmd, personalities


class _Field:
    """What telemetry.FleetRows reads of a sitl.field.Field, from a logged tick."""

    def __init__(self, fleet):
        g = fleet["gnss"]
        self.modelled = True
        self.nav = SimpleNamespace(est_pos=fleet["pos_ned_m"], est_vel=fleet["vel_ned_mps"],
                                   gnss_rows=lambda now: g.copy())


@pytest.mark.parametrize("truth", [False, True])
def test_lockstep_records_are_the_sitl_frames_in_every_mode(truth):
    rng = np.random.default_rng(5)
    n = 2 * len(MODES) + 1
    sysids = list(range(1, n + 1))
    homes, local = rng.uniform(-50, 50, (n, 3)), rng.uniform(-50, 50, (n, 3))
    boots = rng.integers(0, 10**8, n).tolist()
    ticks = [(t, *_tick(rng, n, t, truth)) for t in (0.0, 0.02, 1.0, 12.345678, 4.5e6)]
    rows = tlog_records.rows_of(ticks, EPOCH_US, sysids, homes, local, boots)
    streams = lockstep_tlogs.LOG_STREAMS + (lockstep_tlogs.FIELD_LOG_STREAMS if truth else ())
    due = [(msgid, list(range(len(ticks)))) for msgid, _ in streams]
    stamps = [EPOCH_US + int(t * 1e6) for t, *_ in ticks]
    got = tlog_records.records(due, rows, n, stamps, ORIGIN)
    writer = TlogWriter("/dev/null", EPOCH_US)
    for i, s in enumerate(sysids):
        want = []
        for t, fleet, cmd, personalities in ticks:
            # The SITL's rows of the same state: the plant's arrays where it flies them,
            # the logged (reported) ones as its estimate.
            f = SimpleNamespace(**fleet)
            field = None
            if truth:
                f.pos_ned_m, f.vel_ned_mps = fleet["true_pos"], fleet["true_vel"]
                field = _Field(fleet)
            sitl = telemetry.FleetRows(f, SimpleNamespace(**cmd), EPOCH_US, homes, local, boots,
                                       sysids, [p for p, _ in personalities], field=field)
            sitl.custom_mode = np.array([c for _, c in personalities])
            for msgid, _ in streams:
                msg = telemetry.message(msgid, sitl, ORIGIN, i)
                want.append(writer.stamped(msg.pack(mav.MAVLink(None, srcSystem=s, srcComponent=1)), t))
        assert got[i] == b"".join(want), s
    writer.close()


def test_position_target_is_the_setpoint_in_force_in_every_mode():
    """OFFBOARD and NAV (mission, RTL): the acceleration flown; any other mode the hold
    targets: z the held altitude in the vehicle's own frame, the hold speed along the
    heading. Both the lockstep's and the SITL's rows."""
    n = len(MODES)
    yaw = 0.5
    fleet = dict(time_s=3.0, pos_ned_m=np.zeros((n, 3)), vel_ned_mps=np.zeros((n, 3)),
                 euler_rad=np.tile([0.0, 0.0, yaw], (n, 1)), quat_wxyz=np.tile([1.0, 0, 0, 0], (n, 1)),
                 rates_body_rps=np.zeros((n, 3)), airspeed_mps=np.full(n, 15.0),
                 throttle=np.full(n, 0.5))
    cmd = dict(mode=np.array(MODES, np.int8), armed=np.ones(n, bool),
               accel_ned_mps2=np.tile([1.5, -2.0, 0.25], (n, 1)), hold_alt_m=np.full(n, 600.0),
               hold_speed_mps=np.full(n, 16.0))
    local = np.tile([0.0, 0.0, -12.0], (n, 1))
    rows = tlog_records.rows_of([(3.0, fleet, cmd, [(AUTOPILOT_PX4, 0)] * n)], EPOCH_US,
                             list(range(1, n + 1)), np.zeros((n, 3)), local, [0] * n)
    sitl = telemetry.FleetRows(SimpleNamespace(**fleet), SimpleNamespace(**cmd), EPOCH_US,
                               np.zeros((n, 3)), local, [0] * n, list(range(1, n + 1)),
                               [AUTOPILOT_PX4] * n)
    msgid = mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
    for i, mode in enumerate(MODES):
        for r in (rows, sitl):
            pt = telemetry.message(msgid, r, ORIGIN, i)
            if mode in (Mode.OFFBOARD, Mode.NAV):
                assert pt.type_mask == SETPOINT_TYPE_MASK == 3135, mode.name
                assert (pt.afx, pt.afy, pt.afz) == (1.5, -2.0, 0.25)
                assert (pt.x, pt.y, pt.z, pt.vx, pt.vy) == (0, 0, 0, 0, 0)
            else:
                assert pt.type_mask == HOLD_TARGET_MASK, mode.name
                # 488 m AMSL origin, 600 m held: 112 m above it, z = -112; the vehicle's
                # frame is 12 m above the origin's: -100 there.
                assert pt.z == pytest.approx(-100.0)
                assert (pt.vx, pt.vy) == pytest.approx((16 * math.cos(yaw), 16 * math.sin(yaw)))
                assert (pt.afx, pt.afy, pt.afz) == (0, 0, 0)
    assert set(FIELDS) >= {m for m, _ in lockstep_tlogs.LOG_STREAMS + lockstep_tlogs.FIELD_LOG_STREAMS}


FLIGHT_S = 10.0
# (firmware, what it flies): a vehicle in every mode, NAV as a mission and as RTL.
FLIGHTS = [("px4", "hold"), ("px4", "accel"), ("px4", "attitude"), ("ardupilot", "attitude"),
           ("ardupilot", "mission"), ("px4", "mission"), ("ardupilot", "rtl"), ("px4", "rtl")]
ACCEL = [0.5, -1.25, 0.25]          # exact in float32


def _fly_sitl_and_lockstep_logs(tmp_path):
    """FLIGHTS on a SITL host in this process, its tlogs in tmp_path/sitl; each instant's
    state also to the lockstep's tlog writer, in tmp_path/lockstep. Returns the modes
    flown, each vehicle's (local origin, boot offset us), and the NAV vehicles'
    commanded accelerations by (vehicle, sim ms)."""
    plan = REPO / "configs" / "missions" / "paper_v5_survey.plan"
    flights, accel, n = FLIGHTS, ACCEL, len(FLIGHTS)
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n + 1)]
    host = batch = None
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
        ports = [s.getsockname()[1] for s in sinks]
        vehicles = [VehicleSpec(k + 1, np.array([80.0 * k, 100.0, -100.0]), companion_port=ports[k],
                                gcs_port=ports[n], firmware=fw) for k, (fw, _) in enumerate(flights)]
        spec = ScenarioSpec(DEFAULT_ORIGIN, vehicles)
        host = build_host(spec, load_airframe(DEFAULT_AIRFRAME), load_autopilot(DEFAULT_AUTOPILOT),
                          links=LinkOptions(), log_dir=tmp_path / "sitl",
                          utc_start_s=lockstep_tlogs.LOCKSTEP_EPOCH_US / 1e6)
        sysids = [v.sysid for v in vehicles]
        frames = [(ep.local_origin_ned_m, ep.boot_offset_us) for ep in host.endpoints]
        (tmp_path / "lockstep").mkdir()
        batch = lockstep_tlogs._TlogBatch(
            [tmp_path / "lockstep" / f"vehicle_{s}.tlog" for s in sysids], sysids,
            [ep.home_ned_m for ep in host.endpoints], spec.origin,
            {m: 1 for m, _ in lockstep_tlogs.LOG_STREAMS + lockstep_tlogs.FIELD_LOG_STREAMS}, frames)
        controls = [ep.control for ep in host.endpoints]

        def companion(vc, kind, t):
            if kind == "accel":
                assert vc.take_accel(np.array(accel), t) is None
            elif kind == "attitude":        # ArduPlane flies it in GUIDED only
                why = vc.take_attitude(0.2, 0.05, 0.6, t)
                assert why is None or not vc.in_companion_mode, why

        for vc, (fw, kind) in zip(controls, flights):
            if kind in ("accel", "attitude"):
                companion(vc, kind, 0.0)        # PX4 enters OFFBOARD on a live stream
                assert vc.enter_companion_mode(0.0)[0] == mav.MAV_RESULT_ACCEPTED, (fw, kind)
            elif kind == "mission":
                start_mission_in_process(vc, load_mission(plan, fw), 0.0)
            elif kind == "rtl":
                set_mode_in_process(vc, RTL, 0.0)
        fleet, cmd, dt = host.fleet, host.cmd, host.fleet.dt_s
        flown, nav_accel = set(), {}

        def snapshot(k):
            """The SITL's streams of this instant, and the same state to the lockstep's log."""
            host._snapshot()
            # As the lockstep logs a run with field conditions (the SITL's default GNSS):
            # the EKF's estimate reported, the truth beside it.
            nav = host.field.nav
            reported = lockstep_tlogs.Reported(fleet, nav.est_pos, nav.est_vel)
            truth = {a: np.array(v) for a, v in lockstep_tlogs.field_arrays(host.field, fleet).items()}
            arrays = ({a: np.array(getattr(reported, a)) for a in lockstep_tlogs._FLEET_ARRAYS} | truth,
                      {a: np.array(getattr(cmd, a)) for a in lockstep_tlogs._COMMAND_ARRAYS})
            batch.add(k, fleet.time_s, arrays, [(vc.autopilot, vc.custom_mode) for vc in controls])
            flown.update(Mode(m) for m in cmd.mode)
            for i, (_, kind) in enumerate(flights):
                if kind in ("mission", "rtl"):
                    nav_accel[(i, round(fleet.time_s * 1e3))] = cmd.accel_ned_mps2[i].copy()

        snapshot(0)
        for k in range(1, round(FLIGHT_S / dt) + 1):
            t = fleet.time_s
            for vc, (_, kind) in zip(controls, flights):
                companion(vc, kind, t)
            for ep in host.endpoints:
                ep.before_step()
            fleet.step(cmd, dt)
            snapshot(k)
        host.flush_logs()
        batch.close()
        batch = None
    finally:
        if batch is not None:
            batch.close()
        if host is not None:
            host.close()
        for s in sinks:
            s.close()
    return flown, frames, nav_accel


def test_lockstep_and_sitl_tlogs_agree_on_the_setpoint_in_every_mode_mission_and_rtl(tmp_path):
    """One flight of a SITL host (the distributed run's objects, its own tlogs) with a
    vehicle in every mode: hold, acceleration offboard, attitude (PX4 OFFBOARD and
    ArduPlane GUIDED), and NAV as a mission (AUTO) and as RTL on both personalities.
    Each tick the same state goes to the lockstep's tlog writer (lockstep_tlogs._TlogBatch).
    Every message of the lockstep's streams that carry a time the SITL logged,
    POSITION_TARGET_LOCAL_NED among them, is the lockstep's of that instant, payload
    byte for byte; in NAV the target is the navigator's acceleration (type_mask 3135),
    in hold and attitude the hold targets (3523); and the flight went through every Mode."""
    flown, vehicle_frames, nav_accel = _fly_sitl_and_lockstep_logs(tmp_path)
    assert flown == set(Mode)           # a new mode makes this test fly it too

    # The lockstep's streams that carry a time: a payload then names its instant.
    timed = {getattr(mav, f"MAVLINK_MSG_ID_{t}") for t in (
        "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_LOCAL_NED",
        "ATTITUDE_TARGET", "SYSTEM_TIME")}

    def records(path, sysid):
        """(msgid, frame) of each of the vehicle's own records (8-byte stamp, MAVLink 2)."""
        data, at, out = path.read_bytes(), 0, []
        while at < len(data):
            assert data[at + 8] == 0xFD
            end = at + 8 + 12 + data[at + 9] + (13 if data[at + 10] & 1 else 0)
            frame = data[at + 8:end]
            if frame[5] == sysid:
                out.append((int.from_bytes(frame[7:10], "little"), frame))
            at = end
        return out

    for i, (fw, kind) in enumerate(FLIGHTS):
        s = i + 1
        sitl_log = records(tmp_path / "sitl" / f"vehicle_{s}.tlog", s)
        # Payloads: the SITL's seq is its link's, the lockstep's 0 (so the CRCs differ).
        lock = {(m, f[10:10 + f[1]]) for m, f in records(tmp_path / "lockstep" / f"vehicle_{s}.tlog", s)}
        assert {m for m, _ in sitl_log} >= timed, (fw, kind)
        for m, f in sitl_log:
            assert m not in timed or (m, f[10:10 + f[1]]) in lock, (fw, kind, m, f.hex())
        decoder = mav.MAVLink(None)
        sitl = {}
        for m, f in sitl_log:
            if m == mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED:
                d = decoder.decode(bytearray(f)).to_dict()
                sitl.setdefault(d["time_boot_ms"], d)   # the companion and GCS links' copies
        assert len(sitl) >= 10 * FLIGHT_S, (fw, kind)      # the companion link's 10 Hz
        later = [d for boot_ms, d in sitl.items() if boot_ms - vehicle_frames[i][1] // 1000 >= 1000]
        if kind in ("hold", "attitude"):
            assert {d["type_mask"] for d in later} == {HOLD_TARGET_MASK} == {3523}, (fw, kind)
        elif kind == "accel":
            assert all(d["type_mask"] == 3135 and [d["afx"], d["afy"], d["afz"]] == ACCEL
                       for d in later)
        else:
            turning = 0
            for d in later:
                a = nav_accel[(i, d["time_boot_ms"] - vehicle_frames[i][1] // 1000)]
                assert d["type_mask"] == SETPOINT_TYPE_MASK == 3135, (fw, kind)
                assert [d["afx"], d["afy"], d["afz"]] == np.float32(a).tolist(), (fw, kind)
                turning += math.hypot(d["afx"], d["afy"]) > 0.5
            assert turning > 20, (fw, kind)     # the navigator's turns, not a hold's zeros
