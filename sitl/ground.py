"""The ground under the 6-DOF plant: a wheeled (or skid) contact, as ArduPilot's own
SITL holds a plane on the ground (SIM_Aircraft.cpp, GROUND_BEHAVIOR_FWD_ONLY), plus
rolling friction.

``contact(x, ground_d_m, rolling_mu)`` runs after a physics step whose end state is
at or below the ground (the fleet step tests the height first, so an airborne vehicle
pays one comparison). It projects the state back onto the ground:

- the contact point (the CG: on the ground the vehicle reports its home's altitude, as
  an EKF that set its origin there does) is put back on the ground, never below it;
- the wheels hold the heading and the wings level: roll 0, roll and yaw rates 0; below
  ROTATE_SPEED_MPS the pitch is 0 too, above it the nose may rise (a takeoff rotation)
  but not drop below the horizon;
- the wheels roll along the heading only: no sideways or backwards motion;
- the ground's normal impulse is what stops the step's downward velocity (m * v_down),
  and rolling friction takes ``rolling_mu`` times that impulse from the speed along the
  heading (Coulomb: never reversing it). At rest this is a deceleration of mu * g; with
  lift carrying part of the weight, of mu * (g - L/m), as the wheels carry less.

A vehicle leaves the ground by itself when the step ends above it (lift over weight);
nothing here decides that it flies. Everything is arithmetic on floats so it compiles
with numba into the fleet step.
"""
from __future__ import annotations

import math

from numba import njit

from sitl.dynamics import PD, Q0, Q1, Q2, Q3, P, Q, R, U, V, W, dcm_body_to_ned, euler_from_quat

# Rolling resistance of small pneumatic wheels on a paved runway (0.02-0.05; grass is
# 0.05-0.10): Raymer, "Aircraft Design", table 17.1.
ROLLING_MU = 0.04
# ArduPilot's SITL holds the pitch level below this ground speed (so a parked or slow
# vehicle can't tip), and only forbids nose-down above it.
ROTATE_SPEED_MPS = 5.0


@njit(cache=True)
def contact(x, ground_d_m, rolling_mu):
    """Project state ``x`` (dynamics' layout) onto the ground at down = ``ground_d_m``,
    in place."""
    rot = dcm_body_to_ned(x[Q0], x[Q1], x[Q2], x[Q3])
    u, v, w = x[U], x[V], x[W]
    vn = rot[0, 0] * u + rot[0, 1] * v + rot[0, 2] * w
    ve = rot[1, 0] * u + rot[1, 1] * v + rot[1, 2] * w
    vd = rot[2, 0] * u + rot[2, 1] * v + rot[2, 2] * w
    _, pitch, yaw = euler_from_quat(x[Q0], x[Q1], x[Q2], x[Q3])
    speed = math.sqrt(vn * vn + ve * ve + vd * vd)
    if speed < ROTATE_SPEED_MPS:
        pitch = 0.0
        x[Q] = 0.0
    elif pitch < 0.0:
        pitch = 0.0
        x[Q] = 0.0
    x[P] = 0.0
    x[R] = 0.0
    cy, sy = math.cos(yaw), math.sin(yaw)
    along = max(vn * cy + ve * sy, 0.0)
    impulse = max(vd, 0.0)                 # per unit mass, m/s
    along = max(along - rolling_mu * impulse, 0.0)
    vd = min(vd, 0.0)
    # Attitude (0, pitch, yaw) as a quaternion (messages.frames.quat_from_euler, roll 0).
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    ch, sh = math.cos(yaw / 2), math.sin(yaw / 2)
    x[Q0], x[Q1], x[Q2], x[Q3] = cp * ch, -sp * sh, sp * ch, cp * sh
    rot = dcm_body_to_ned(x[Q0], x[Q1], x[Q2], x[Q3])
    vn, ve = along * cy, along * sy
    x[U] = rot[0, 0] * vn + rot[1, 0] * ve + rot[2, 0] * vd
    x[V] = rot[0, 1] * vn + rot[1, 1] * ve + rot[2, 1] * vd
    x[W] = rot[0, 2] * vn + rot[1, 2] * ve + rot[2, 2] * vd
    x[PD] = ground_d_m
