"""Autopilot gain design by successive loop closure (Beard & McLain ch. 6).

Each loop is closed around a low-order model of the airframe linearised at the design
point (cruise, sea level), with its bandwidth chosen a factor of ~5-10 apart from the loop
inside it: servo 50 rad/s > roll rate 12 rad/s > bank 4 rad/s; short period ~27 rad/s > normal specific force
6 rad/s > hold altitude 0.6 rad/s; the formation guidance outside all of them runs at
~0.5 rad/s. ``python -m sitl.design`` prints the gains that configs/autopilot.toml holds;
tests/test_autopilot.py checks the two agree.
"""
from __future__ import annotations

import argparse
import math

from messages.distribution import AIRFRAME, config_file
from sitl.airframe import Airframe, airframe_record, load_airframe
from sitl.dynamics import isa_density

# Design choices: bandwidths (rad/s) and damping ratios.
ROLL_TAU_S = 0.25          # bank loop time constant
ROLL_RATE_BW_RPS = 12.0    # roll-rate integral loop
ROLL_RATE_MAX_DPS = 90.0
NORMAL_BW_RPS = 6.0
PITCH_BW_RPS = 2.0         # attitude mode's pitch loop, a third of the normal force loop
DUTCH_ROLL_ZETA = 0.7
SIDE_BW_RPS = 2.0
AXIAL_BW_RPS = 4.0
HOLD_ALT_BW_RPS, HOLD_ALT_ZETA = 0.6, 0.9
HOLD_SPEED_BW_RPS = 0.6


def design_gains(af: Airframe, airspeed_mps: float | None = None, alt_m: float = 0.0) -> dict:
    rec = airframe_record(af)[0]
    va = airspeed_mps or af.cruise_mps
    rho = isa_density(alt_m)
    qbar_s = 0.5 * rho * va ** 2 * af.area_m2
    qsb, qsc = qbar_s * af.span_m, qbar_s * af.chord_m

    # Roll rate: p/da = a2 / (s + a1) (Beard & McLain 5.26). Feedforward a1/a2 gives the
    # commanded rate in steady state; the integral on the rate error closes
    # s^2 + a1 s + a2 ki = 0 at ROLL_RATE_BW (well damped, since a1 is ~27 /s). The bank
    # loop outside it is a first order lag of ROLL_TAU_S (about 1/4 of the rate loop's
    # bandwidth).
    c_p_p = rec["gamma3"] * af.c_ell_p + rec["gamma4"] * af.c_n_p
    c_p_da = rec["gamma3"] * af.c_ell_delta_a + rec["gamma4"] * af.c_n_delta_a
    a_phi1 = -qsb * c_p_p * af.span_m / (2 * va)
    a_phi2 = qsb * c_p_da
    roll_rate_ff = a_phi1 / a_phi2
    roll_rate_ki = ROLL_RATE_BW_RPS ** 2 / a_phi2
    roll_rate_kp = max(0.0, (2 * 0.8 * ROLL_RATE_BW_RPS - a_phi1) / a_phi2)

    # Normal specific force: quasi-static gain from elevator (alpha settles where the
    # pitching moment is zero), short-period frequency from the alpha/q model.
    k_normal = (qbar_s / af.mass_kg) * abs(af.c_l_delta_e
                                            - af.c_l_alpha * af.c_m_delta_e / af.c_m_alpha)
    z_alpha = -qbar_s * af.c_l_alpha / (af.mass_kg * va)
    m_alpha = qsc * af.c_m_alpha / af.iyy_kgm2
    m_q = qsc * af.c_m_q * af.chord_m / (2 * va) / af.iyy_kgm2
    w_sp = math.sqrt(z_alpha * m_q - m_alpha)
    # Integral loop crossing at NORMAL_BW; the PI zero at the short period.
    normal_ki = NORMAL_BW_RPS / k_normal
    normal_kp = normal_ki / w_sp

    # Yaw: dutch roll ~ N_beta stiffness and N_r damping; the damper adds N_dr * k.
    n_beta = qsb * af.c_n_beta / af.izz_kgm2
    n_r = qsb * af.c_n_r * af.span_m / (2 * va) / af.izz_kgm2
    n_dr = qsb * af.c_n_delta_r / af.izz_kgm2
    w_dr = math.sqrt(n_beta)
    yaw_damper_k = max(0.0, (2 * DUTCH_ROLL_ZETA * w_dr + n_r) / abs(n_dr))
    # Steady side force per rudder: beta settles at -C_n_dr/C_n_beta * dr.
    k_side = (qbar_s / af.mass_kg) * abs(af.c_y_beta * (-af.c_n_delta_r / af.c_n_beta)
                                          + af.c_y_delta_r)
    side_ki = SIDE_BW_RPS / k_side
    side_kp = side_ki / w_dr

    # Axial: the motor pole is cancelled by the PI zero, loop crossing at AXIAL_BW.
    axial_ki = AXIAL_BW_RPS
    axial_kp = AXIAL_BW_RPS * af.motor_tau_s

    return {
        "roll_tau_s": ROLL_TAU_S, "roll_rate_max_dps": ROLL_RATE_MAX_DPS,
        "roll_rate_ff": roll_rate_ff, "roll_rate_kp": roll_rate_kp, "roll_rate_ki": roll_rate_ki,
        "normal_kp": normal_kp, "normal_ki": normal_ki, "pitch_tau_s": 1.0 / PITCH_BW_RPS,
        "yaw_damper_k": yaw_damper_k, "side_kp": side_kp, "side_ki": side_ki,
        "axial_kp": axial_kp, "axial_ki": axial_ki,
        "hold_alt_kp": HOLD_ALT_BW_RPS ** 2, "hold_alt_kd": 2 * HOLD_ALT_ZETA * HOLD_ALT_BW_RPS,
        "hold_speed_kp": HOLD_SPEED_BW_RPS,
        # The models behind the gains, for the record.
        "_a_phi1": a_phi1, "_a_phi2": a_phi2, "_k_normal": k_normal, "_w_short_period": w_sp,
        "_w_dutch_roll": w_dr, "_k_side": k_side,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Print autopilot gains by successive loop closure")
    ap.add_argument("--airframe", default=str(config_file(AIRFRAME)))
    args = ap.parse_args(argv)
    for key, value in design_gains(load_airframe(args.airframe)).items():
        print(f"{key} = {value:.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
