"""companion.trajectory: the virtual leader's kinds, config, and the main leader and the
paper's five-vehicle V flying it under guidance as point masses."""
from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from companion.graph import load_graph
from companion.guidance import PAPER, Slot, guidance_command
from companion.trajectory import ConstantRateTurn, StraightLevel, WaypointPath, load_trajectory
from messages.config import ConfigError, Section

DEG = math.pi / 180
B1_START = (0.0, 100.0, -100.0)  # (29)


def test_straight_level_is_papers_34_from_b1():
    # (34) as docs/design.md reads it: B1's start + 15 t north. t = 2: (30, 100, -100).
    vl = StraightLevel(B1_START).at(2.0)
    assert_allclose(vl.pos_ned_m, [30.0, 100.0, -100.0])
    assert_allclose(vl.vel_ned_mps, [15.0, 0.0, 0.0])
    assert_allclose(vl.acc_ned_mps2, np.zeros(3))
    assert_allclose(StraightLevel(B1_START, 15.0, 90 * DEG).at(2.0).pos_ned_m, [0.0, 130.0, -100.0],
                    atol=1e-12)


def test_turn_by_hand():
    # V = 15, w = 0.1 rad/s -> R = 150 m, turning right after 10 s straight from (0, 0, -100):
    # at t = 10 it is at (150, 0); the centre is 150 m east, (150, 150). A quarter turn later,
    # t = 10 + (pi/2)/0.1, it heads east at (300, 150); centripetal V w = 1.5 m/s^2 towards
    # the centre, i.e. (-1.5, 0, 0) there.
    turn = ConstantRateTurn((0.0, 0.0, -100.0), 15.0, 0.0, 0.1, 10.0)
    assert_allclose(turn.at(10.0).pos_ned_m, [150.0, 0.0, -100.0])
    q = turn.at(10.0 + math.pi / 2 / 0.1)
    assert_allclose(q.pos_ned_m, [300.0, 150.0, -100.0], atol=1e-9)
    assert_allclose(q.vel_ned_mps, [0.0, 15.0, 0.0], atol=1e-12)
    assert_allclose(q.acc_ned_mps2, [-1.5, 0.0, 0.0], atol=1e-12)
    for t in np.linspace(10.0, 80.0, 15):
        assert np.linalg.norm(turn.at(t).pos_ned_m[:2] - [150.0, 150.0]) == pytest.approx(150.0)


def _check_derivatives(traj, times, h=1e-4):
    for t in times:
        a, b = traj.at(t - h), traj.at(t + h)
        assert_allclose((b.pos_ned_m - a.pos_ned_m) / (2 * h), traj.at(t).vel_ned_mps, atol=1e-5)
        assert_allclose((b.vel_ned_mps - a.vel_ned_mps) / (2 * h), traj.at(t).acc_ned_mps2, atol=1e-4)


def test_turn_velocity_and_acceleration_are_derivatives():
    _check_derivatives(ConstantRateTurn((0.0, 0.0, -100.0), 15.0, 0.3, -0.12, 5.0), np.linspace(6, 70, 9))


SQUARE = [[0.0, 0.0, 0.0], [300.0, 0.0, 0.0], [300.0, 300.0, 0.0]]


def test_waypoints_by_hand():
    # 90 deg corner at (300, 0), R = 100: fillet half-length T = 100 tan 45 = 100. Line 0-200 m,
    # arc 100 pi/2 = 157.08 m centred on (200, 100), line from (300, 100) to (300, 300).
    path = WaypointPath(SQUARE, 15.0, 100.0)
    assert path.length_m == pytest.approx(200 + 50 * math.pi + 200)
    assert_allclose(path.at(10.0).pos_ned_m, [150.0, 0.0, 0.0])                # s = 150
    # mid-arc, s = 200 + 78.54: (200 + 100 sin 45, 100 (1 - cos 45)) = (270.711, 29.289),
    # heading 45 deg, 15 (0.7071, 0.7071); acceleration V^2/R = 2.25 towards (200, 100).
    mid = path.at((200 + 25 * math.pi) / 15)
    assert_allclose(mid.pos_ned_m, [270.711, 29.289, 0.0], atol=1e-3)
    assert_allclose(mid.vel_ned_mps, [10.6066, 10.6066, 0.0], atol=1e-4)
    assert_allclose(mid.acc_ned_mps2, [-1.59099, 1.59099, 0.0], atol=1e-5)
    assert_allclose(path.at((200 + 50 * math.pi + 100) / 15).pos_ned_m, [300.0, 200.0, 0.0], atol=1e-9)
    # past the end it flies on along the last leg; before t = 0 back along the first
    assert_allclose(path.at(path.length_m / 15 + 2).pos_ned_m, [300.0, 330.0, 0.0], atol=1e-9)
    assert_allclose(path.at(-1.0).pos_ned_m, [-15.0, 0.0, 0.0])


def test_waypoints_are_continuous_at_constant_speed_in_3d():
    path = WaypointPath([[0, 0, -100], [400, 0, -120], [400, 400, -100], [0, 500, -100]], 15.0, 80.0)
    dt = 0.05
    prev = path.at(-1.0)
    for t in np.arange(-1.0 + dt, path.length_m / 15 + 5, dt):
        cur = path.at(t)
        assert np.linalg.norm(cur.vel_ned_mps) == pytest.approx(15.0)
        assert np.linalg.norm(cur.pos_ned_m - prev.pos_ned_m) <= 15.0 * dt + 1e-9
        prev = cur
    _check_derivatives(path, np.linspace(1, path.length_m / 15 - 1, 25))


@pytest.mark.parametrize("pts, match", [
    ([[0, 0, 0]], "at least two"),
    ([[0, 0, 0], [0, 0, 0], [10, 0, 0]], "repeats"),
    ([[0, 0, 0], [300, 0, 0], [0, 0, 0]], "reverses"),
    ([[0, 0, 0], [300, 0, 0], [300, 50, 0], [0, 50, 0]], "too short"),
])
def test_bad_waypoints(pts, match):
    with pytest.raises(ValueError, match=match):
        WaypointPath(pts, 15.0, 100.0)


def test_load_trajectory():
    t = load_trajectory(Section({}, "trajectory"), B1_START)
    assert t == StraightLevel(B1_START, 15.0, 0.0)
    turn = {"kind": "turn", "turn_rate_deg_s": 6.0, "turn_start_s": 20}
    t = load_trajectory(Section(turn, "trajectory"), B1_START)
    assert isinstance(t, ConstantRateTurn) and t.turn_rate_rad_s == pytest.approx(6 * DEG)
    t = load_trajectory(Section({"kind": "waypoints", "waypoints_ned_m": SQUARE}, "trajectory"), B1_START)
    assert isinstance(t, WaypointPath)
    reverse = [[0, 0, 0], [9, 0, 0], [0, 0, 0]]
    for table, match in [({"kind": "loop"}, "kind = 'loop'"),
                         ({"kind": "waypoints"}, "waypoints_ned_m = None"),
                         ({"kind": "waypoints", "waypoints_ned_m": [[0, 0], [1, 1]]}, "3 finite numbers"),
                         ({"kind": "waypoints", "waypoints_ned_m": reverse}, "reverses"),
                         ({"speed": 15}, "unknown key"), ({"speed_mps": 0}, "speed_mps = 0")]:
        with pytest.raises(ConfigError, match=match):
            load_trajectory(Section(table, "trajectory"), B1_START)


# --------------------------------------------------------- the main leader flies it

def fly_main_leader(traj, p0, v0, t_end, feedforward=True, dt=0.02):
    p, v, params = np.array(p0, float), np.array(v0, float), PAPER
    for k in range(int(round(t_end / dt))):
        vl = traj.at(k * dt)
        a = guidance_command(p, v, vl.pos_ned_m, vl.vel_ned_mps, Slot(0.0), params,
                             a_ff_ned_mps2=vl.acc_ned_mps2 if feedforward else None).a_ned_mps2
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
    return p - traj.at(t_end).pos_ned_m


def test_main_leader_on_34_from_its_initial_state_needs_no_command():
    err = fly_main_leader(StraightLevel(B1_START), B1_START, (15.0, 0, 0), 20.0)
    assert np.linalg.norm(err) < 1e-9


def test_main_leader_converges_onto_the_trajectory_from_an_offset():
    # d_e = 0: a = f1 e + f2 e' on every axis, wn 0.4, zeta 0.75: 5 m off decays as
    # ~exp(-0.3 t): below 1e-3 m after 40 s.
    err = fly_main_leader(StraightLevel(B1_START), (0.0, 105.0, -97.0), (15.0, 0, 0), 40.0)
    assert np.linalg.norm(err) < 1e-3


def test_main_leader_in_a_turn_lags_without_feedforward_and_not_with_it():
    # The circle (R = 150 m, w = 0.1 rad/s) is a sinusoid of amplitude R at w on N and E.
    # Error transfer of the PD tracker: E/R = s^2 / (s^2 + f2 s + f1); at s = j0.1:
    # |-0.01| / |0.16 - 0.01 + j 0.06| = 0.01 / 0.161555 = 0.061898, so the steady error is
    # 150 * 0.061898 = 9.285 m (commands ~1.5 m/s^2: no saturation, the linear result holds).
    # Feeding the path's acceleration forward makes the error equation homogeneous: ~0.
    turn = ConstantRateTurn(B1_START, 15.0, 0.0, 0.1, 0.0)
    lag = np.linalg.norm(fly_main_leader(turn, B1_START, (15.0, 0, 0), 60.0, feedforward=False))
    assert lag == pytest.approx(9.285, abs=0.05)
    assert np.linalg.norm(fly_main_leader(turn, B1_START, (15.0, 0, 0), 60.0)) < 0.05


PAPER_V = """
[formation]
d_e_m = 10.0
[[vehicles]]
sysid = 1
pos_ned_m = [0.0, 100.0, -100.0]
vel_body_mps = [15.0, 0.0, 0.0]
[[vehicles]]
sysid = 2
leader = 1
az_cmd_deg = 20.0
pos_ned_m = [-20.0, 95.0, -90.0]
vel_body_mps = [16.0, 0.0, 0.0]
[[vehicles]]
sysid = 3
leader = 1
az_cmd_deg = -20.0
pos_ned_m = [-20.0, 105.0, -85.0]
vel_body_mps = [16.0, 0.0, 0.0]
[[vehicles]]
sysid = 4
leader = 2
az_cmd_deg = 20.0
pos_ned_m = [-35.0, 70.0, -85.0]
vel_body_mps = [15.5, 0.0, 0.0]
[[vehicles]]
sysid = 5
leader = 3
az_cmd_deg = -20.0
pos_ned_m = [-40.0, 130.0, -90.0]
vel_body_mps = [15.5, 0.0, 0.0]
"""


@pytest.mark.parametrize("mode", ["front", "leader"])
def test_the_papers_five_point_masses_form_the_v(mode):
    # (29)-(34), wings level heading north so body velocity = NED velocity. Each vehicle
    # follows its leader's state of the step before and is repelled by all others.
    doc = tomllib.loads(PAPER_V.replace("[formation]", f"[formation]\nmode = '{mode}'"))
    graph = load_graph(doc, "paper_v")
    pos = {v["sysid"]: np.array(v["pos_ned_m"], float) for v in doc["vehicles"]}
    vel = {v["sysid"]: np.array(v["vel_body_mps"], float) for v in doc["vehicles"]}
    traj, params, dt, min_sep = StraightLevel(tuple(pos[1])), PAPER, 0.04, math.inf
    for k in range(int(60 / dt)):
        vl, acc, outs = traj.at(k * dt), {}, {}
        for n in graph.nodes:
            others = [j for j in graph.sysids if j != n.sysid]
            nb, nv = np.array([pos[j] for j in others]), np.array([vel[j] for j in others])
            if n.leader is None:
                o = guidance_command(pos[n.sysid], vel[n.sysid], vl.pos_ned_m, vl.vel_ned_mps, Slot(0.0),
                                     params, nb, nv, vl.acc_ned_mps2)
            else:
                o = guidance_command(pos[n.sysid], vel[n.sysid], pos[n.leader], vel[n.leader], n.slot,
                                     params, nb, nv)
            acc[n.sysid], outs[n.sysid] = o.a_ned_mps2, o
        for i in graph.sysids:
            pos[i], vel[i] = pos[i] + vel[i] * dt + 0.5 * acc[i] * dt * dt, vel[i] + acc[i] * dt
        min_sep = min(min_sep, min(np.linalg.norm(pos[a] - pos[b]) for a in pos for b in pos if a < b))
    for n in graph.nodes[1:]:
        o = outs[n.sysid]
        assert o.dist_m == pytest.approx(n.slot.d_e_m, abs=0.1)
        assert o.az_rad / DEG == pytest.approx(n.slot.az_cmd_rad / DEG, abs=0.5)
        assert o.el_rad / DEG == pytest.approx(0.0, abs=0.5)
    east = {i: pos[i][1] - pos[1][1] for i in pos}
    assert east[2] < 0 and east[4] < east[2] and east[3] > 0 and east[5] > east[3]  # B2, B4 west
    assert np.linalg.norm(pos[1] - StraightLevel(B1_START).at(60.0).pos_ned_m) < 0.01
    assert min_sep > 5.0
