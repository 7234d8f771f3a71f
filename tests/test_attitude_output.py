"""The companion's attitude output (companion.attitude): the behaviours' acceleration (21)
as roll (27), pitch and throttle, checked against numbers worked by hand from the paper
MAV's data (configs/airframes/paper_mav.toml, typed here) and against the SITL's own
6-DOF trim, an independent solver of the full model."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.attitude import (
    AttitudeLimits,
    attitude_command,
    isa_density_kgm3,
    load_airframe_model,
    resolve_output,
)
from messages.config import ConfigError
from messages.distribution import DEFAULT_AIRFRAME
from messages.mavlink_profile import AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4

G = 9.80665
M, S, B, T_MAX = 0.445, 0.089, 0.61, 3.2          # the paper's mass, area, span, thrust
CL0, CLA, CLDE = 0.23, 3.959, 0.13
CM0, CMA, CMDE = 0.0135, -1.934, -0.99
CDP, CDDE, E = 0.043, 0.0135, 0.9
V = 15.0
QS = 0.5 * 1.225 * V * V * S                       # 12.2653 N at sea level
LIMITS = AttitudeLimits(math.radians(45.0), math.radians(30.0), 0.5)


@pytest.fixture(scope="module")
def airframe():
    return load_airframe_model(DEFAULT_AIRFRAME)


def trim(c_l: float) -> tuple[float, float]:
    """alpha, elevator for lift coefficient c_l and zero pitching moment: the 2 x 2
    linear system solved numerically (the module writes it in closed form)."""
    alpha, de = np.linalg.solve([[CLA, CLDE], [CMA, CMDE]], [c_l - CL0, -CM0])
    return float(alpha), float(de)


def drag(c_l: float) -> float:
    _, de = trim(c_l)
    return QS * (CDP + c_l * c_l / (math.pi * E * B * B / S) + CDDE * abs(de))


def level_pitch_and_throttle(n: float, lift_n: float | None = None, extra_thrust_n: float = 0.0
                             ) -> tuple[float, float, float]:
    """alpha of a level turn at load factor n, throttle, thrust: the thrust is the drag
    at the demanded lift (lift_n, default the weight times n) plus extra_thrust_n, and
    carries T sin(alpha) of the lift, so the wing makes the rest."""
    lift_n = M * G * n if lift_n is None else lift_n
    thrust = drag(lift_n / QS) + extra_thrust_n
    alpha0, _ = trim(lift_n / QS)
    alpha, _ = trim((M * G * n - thrust * math.sin(alpha0)) / QS)
    return alpha, thrust / T_MAX, thrust


def test_straight_and_level_is_wings_level_at_the_trim(airframe):
    cmd = attitude_command([0.0, 0.0, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    alpha, throttle, _ = level_pitch_and_throttle(1.0)
    assert cmd.roll_rad == 0.0
    assert cmd.pitch_rad == pytest.approx(alpha, abs=1e-9)
    assert cmd.throttle == pytest.approx(throttle, abs=1e-9)
    # By hand: C_L = 0.445 * 9.80665 / 12.2653 = 0.3558; alpha ~ 0.0330 rad (1.89 deg);
    # drag ~ 0.667 N, a fifth of full thrust.
    assert cmd.pitch_rad == pytest.approx(0.0330, abs=2e-4)
    assert cmd.throttle == pytest.approx(0.208, abs=2e-3)


def test_agrees_with_the_6dof_trim(airframe):
    # The SITL's trim solves the full model (lift, drag, moments, thrust) by least
    # squares: the attitude law's level flight must be that trim, within what the law's
    # model leaves out (pitch-rate terms, zero in steady flight).
    from sitl.airframe import load_airframe
    from sitl.trim import trim_level
    for speed, alt in ((15.0, 0.0), (15.0, 100.0), (18.0, 0.0)):
        t = trim_level(load_airframe(DEFAULT_AIRFRAME), speed, alt_amsl_m=alt)
        cmd = attitude_command([0.0, 0.0, 0.0], [speed, 0.0, 0.0], airframe, LIMITS,
                               isa_density_kgm3(alt))
        assert cmd.pitch_rad == pytest.approx(t.alpha_rad, abs=2e-4), (speed, alt)
        assert cmd.throttle == pytest.approx(t.throttle, abs=3e-3), (speed, alt)


def test_a_level_turn_banks_by_27_and_pulls_its_load_factor(airframe):
    # Heading north, a = g tan(30 deg) to the right: (27) gives phi = atan2(a_y, g) = 30
    # deg right wing down; the pitch is the alpha of n = 1 / cos 30 times cos 30.
    a_lat = G * math.tan(math.radians(30.0))
    cmd = attitude_command([0.0, a_lat, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    n = 1.0 / math.cos(math.radians(30.0))
    alpha, _, _ = level_pitch_and_throttle(n)
    assert math.degrees(cmd.roll_rad) == pytest.approx(30.0, abs=1e-9)
    assert cmd.pitch_rad == pytest.approx(alpha * math.cos(math.radians(30.0)), abs=1e-9)
    # The same turn heading east: the velocity frame turns with the aircraft.
    cmd_e = attitude_command([-a_lat, 0.0, 0.0], [0.0, V, 0.0], airframe, LIMITS)
    assert math.degrees(cmd_e.roll_rad) == pytest.approx(30.0, abs=1e-9)
    left = attitude_command([0.0, -a_lat, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    assert math.degrees(left.roll_rad) == pytest.approx(-30.0, abs=1e-9)


def test_the_bank_limit_keeps_the_vertical_part_of_the_demand(airframe):
    # 2 g to the right wants 63.4 deg of bank; at the 45 deg limit the lift keeps the
    # weight (g / cos 45 per unit mass), so the aircraft turns at g tan 45 and holds its
    # height: the same attitude as a demand of exactly g tan 45.
    cmd = attitude_command([0.0, 2 * G, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    at_limit = attitude_command([0.0, G, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    assert math.degrees(cmd.roll_rad) == pytest.approx(45.0, abs=1e-9)
    assert cmd.pitch_rad == pytest.approx(at_limit.pitch_rad, abs=1e-12)
    assert cmd.throttle == pytest.approx(at_limit.throttle, abs=1e-12)


def test_a_climb_demand_leads_the_flight_path_by_the_autopilot_lag(airframe):
    # 1 m/s^2 up: gamma_dot_c = 1/15 rad/s; Z_alpha = q S C_La / (m V) = 12.2653 * 3.959 /
    # (0.445 * 15) = 7.2746 /s; lead = tau + 1/Z_alpha = 0.5 + 0.1375 s.
    cmd = attitude_command([0.0, 0.0, -1.0], [V, 0.0, 0.0], airframe, LIMITS)
    level = attitude_command([0.0, 0.0, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    z_alpha = QS * CLA / (M * V)
    assert z_alpha == pytest.approx(7.2746, abs=1e-3)
    assert cmd.gamma_cmd_rad == pytest.approx((0.5 + 1.0 / z_alpha) / V, abs=1e-9)
    alpha, _, thrust = level_pitch_and_throttle(1.0, lift_n=M * (G + 1.0))
    assert cmd.pitch_rad == pytest.approx(cmd.gamma_cmd_rad + alpha, abs=1e-9)
    assert cmd.thrust_n == pytest.approx(thrust, abs=1e-9)
    assert cmd.pitch_rad - level.pitch_rad == pytest.approx(0.0425, abs=5e-4)
    assert cmd.roll_rad == 0.0
    # A climb already under way at gamma = 5 deg with no demand: pitch = gamma + alpha
    # of the weight's normal part (n = cos gamma), with the thrust that also carries
    # the weight's axial part.
    g5 = math.radians(5.0)
    climbing = attitude_command([0.0, 0.0, 0.0], [V * math.cos(g5), 0.0, -V * math.sin(g5)],
                                airframe, LIMITS)
    alpha, _, _ = level_pitch_and_throttle(math.cos(g5), extra_thrust_n=M * G * math.sin(g5))
    assert climbing.pitch_rad == pytest.approx(g5 + alpha, abs=1e-9)
    # Its throttle carries the weight's axial part too: m g sin(gamma) = 0.380 N more.
    assert climbing.thrust_n - level.thrust_n == pytest.approx(M * G * math.sin(g5), abs=0.01)


def test_an_axial_demand_is_mass_times_acceleration_of_thrust(airframe):
    level = attitude_command([0.0, 0.0, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    faster = attitude_command([1.0, 0.0, 0.0], [V, 0.0, 0.0], airframe, LIMITS)
    assert faster.thrust_n - level.thrust_n == pytest.approx(M * 1.0, abs=1e-9)
    assert faster.throttle - level.throttle == pytest.approx(M / T_MAX, abs=1e-9)
    # 0.445 N more thrust carries 0.445 sin(alpha) N of the weight: a little less alpha.
    alpha, _, _ = level_pitch_and_throttle(1.0, extra_thrust_n=M * 1.0)
    assert faster.pitch_rad == pytest.approx(alpha, abs=1e-9)
    assert level.pitch_rad - faster.pitch_rad == pytest.approx(3.3e-4, abs=0.3e-4)
    # Throttle stays in 0..1 whatever the demand.
    assert attitude_command([30.0, 0.0, 0.0], [V, 0.0, 0.0], airframe, LIMITS).throttle == 1.0
    assert attitude_command([-30.0, 0.0, 0.0], [V, 0.0, 0.0], airframe, LIMITS).throttle == 0.0


def test_limits_and_degenerate_inputs_stay_finite(airframe):
    steep = attitude_command([0.0, 0.0, -30.0], [V, 0.0, 0.0], airframe, LIMITS)
    assert steep.pitch_rad == pytest.approx(math.radians(30.0))
    for vel in ([0.0, 0.0, 0.0], [math.nan, 0.0, 0.0]):
        cmd = attitude_command([0.0, 3.0, 0.0], vel, airframe, LIMITS)
        assert all(math.isfinite(x) for x in (cmd.roll_rad, cmd.pitch_rad, cmd.throttle))
        assert abs(cmd.roll_rad) <= LIMITS.bank_max_rad and 0.0 <= cmd.throttle <= 1.0


def test_isa_density():
    # ISA table: 1.2250 kg/m^3 at sea level, 1.1117 at 1000 m, 0.9091 at 3000 m.
    assert isa_density_kgm3(0.0) == pytest.approx(1.2250, abs=1e-4)
    assert isa_density_kgm3(1000.0) == pytest.approx(1.1117, abs=2e-4)
    assert isa_density_kgm3(3000.0) == pytest.approx(0.9091, abs=2e-4)


def test_auto_output_is_acceleration_only_where_advertised():
    assert resolve_output("auto", AUTOPILOT_PX4, True) == "acceleration"
    assert resolve_output("auto", AUTOPILOT_PX4, False) == "attitude"
    assert resolve_output("auto", AUTOPILOT_ARDUPILOT, True) == "attitude"
    assert resolve_output("auto", AUTOPILOT_ARDUPILOT, False) == "attitude"
    assert resolve_output("acceleration", AUTOPILOT_ARDUPILOT, False) == "acceleration"
    assert resolve_output("attitude", AUTOPILOT_PX4, True) == "attitude"


def test_output_config_errors_name_the_key(tmp_path):
    from companion_support import swarm_id, write_scenario

    from companion.scenario import load_companion_scenario
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2],
                          companion={"output": '"thrust"'})
    with pytest.raises(ConfigError, match=r"companion\.output = 'thrust': expected one of auto"):
        load_companion_scenario(path)
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2])
    path.write_text(path.read_text().replace('name = "B2"', 'name = "B2"\noutput = "angles"'))
    with pytest.raises(ConfigError, match=r"vehicles\[1\]\.output = 'angles'"):
        load_companion_scenario(path)
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2],
                          companion={"airframe": '"nope.toml"'})
    with pytest.raises(ConfigError, match="nope.toml"):
        load_companion_scenario(path).output_for(2)
    # A relative airframe is read next to the scenario.
    (tmp_path / "af.toml").write_text(DEFAULT_AIRFRAME.read_text().replace("mass_kg = 0.445",
                                                                          "mass_kg = 0.5"))
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2],
                          companion={"airframe": '"af.toml"'})
    assert load_companion_scenario(path).output_for(2).airframe.mass_kg == 0.5
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1, 2],
                          companion={"output": '"attitude"', "bank_max_deg": 90})
    with pytest.raises(ConfigError, match="bank_max_deg = 90"):
        load_companion_scenario(path)


def test_in_a_crosswind_the_aerodynamics_follow_the_airspeed(airframe):
    # A 5 m/s crosswind at 15 m/s airspeed: the vehicle crabs, ground speed
    # sqrt(15^2 - 5^2). Level and unaccelerated, lift and drag are the air's: the same
    # pitch and throttle as at 15 m/s in still air. On the ground speed alone it would
    # pitch up for the 11 % of dynamic pressure it thinks it lacks.
    ground = math.sqrt(15.0 ** 2 - 5.0 ** 2)
    still = attitude_command([0.0, 0.0, 0.0], [15.0, 0.0, 0.0], airframe, LIMITS)
    crab = attitude_command([0.0, 0.0, 0.0], [ground, 0.0, 0.0], airframe, LIMITS,
                            airspeed_mps=15.0)
    naive = attitude_command([0.0, 0.0, 0.0], [ground, 0.0, 0.0], airframe, LIMITS)
    assert crab.pitch_rad == pytest.approx(still.pitch_rad, abs=1e-12)
    assert crab.throttle == pytest.approx(still.throttle, abs=1e-12)
    assert naive.pitch_rad > still.pitch_rad + math.radians(0.5)
