"""A pilot's sticks, as MANUAL_CONTROL carries them (what QGroundControl's virtual
joystick and MAVProxy's joystick module send), flown the way ArduPlane's FBWA and PX4's
Stabilized and Altitude modes fly them. Pure: sticks and limits in, setpoints out.

MANUAL_CONTROL axes (common.xml): x pitch (+ forward, nose down), y roll (+ right),
z throttle (0..1000 on both firmwares' fixed-wing mapping), r yaw; each +-1000.

- ArduPlane FBWA (ArduPlane/mode_fbwa.cpp, Attitude.cpp): roll = stick x ROLL_LIMIT_DEG;
  pitch stick forward down to PTCH_LIM_MIN_DEG, back up to PTCH_LIM_MAX_DEG; throttle as the
  stick (FBWA leaves the throttle to the pilot).
- PX4 Stabilized (FixedwingAttitudeControl's manual attitude): roll = stick x FW_R_LIM,
  pitch = stick x FW_P_LIM_MAX/MIN (pulled back is nose up), throttle as the stick.
- PX4 Altitude (FixedwingPositionControl's altitude-controlled mode): roll as in
  Stabilized; the pitch stick asks for a climb (back) or sink (forward) rate up to
  FW_T_CLMB_MAX / FW_T_SINK_MAX, centred it holds the altitude it was released at; the
  throttle stick sets the airspeed, FW_AIRSPD_MIN at 0, FW_AIRSPD_TRIM at half,
  FW_AIRSPD_MAX at full.
- PX4 Position (FixedwingPositionControl's manual position mode): Altitude's, and with
  the roll and yaw sticks within HDG_HOLD_MAN_INPUT_THRESH of centre once the yaw rate
  is under HDG_HOLD_YAWRATE_THRESH, the course is held: the line it was flying when it
  locked is tracked (NPFG, HDG_HOLD_DIST_NEXT ahead), so wind does not drift it off.

Loss of the stream (RC failsafe): ArduPlane's short failsafe (CIRCLE) after
FS_SHORT_TIMEOUT and long failsafe (RTL) after FS_LONG_TIMEOUT, with THR_FAILSAFE on;
PX4's NAV_RCL_ACT (2: Return) after COM_RC_LOSS_T.
"""
from __future__ import annotations

import math

STICK_MAX = 1000.0
# PX4's heading hold in Position mode (FixedwingPositionControl.cpp).
HDG_HOLD_MAN_INPUT_THRESH = 0.01      # of full stick
HDG_HOLD_YAWRATE_THRESH_RPS = 0.15
HDG_HOLD_DIST_NEXT_M = 3000.0


def _axis(v: float) -> float:
    v = float(v)
    if not math.isfinite(v):
        return 0.0
    return min(max(v / STICK_MAX, -1.0), 1.0)


def throttle_of(z: float) -> float:
    z = float(z)
    return min(max(z / STICK_MAX, 0.0), 1.0) if math.isfinite(z) else 0.0


def attitude_from_sticks(x: float, y: float, z: float, roll_limit_deg: float,
                         pitch_max_deg: float, pitch_min_deg: float) -> tuple[float, float, float]:
    """(roll rad, pitch rad, throttle 0..1): FBWA / Stabilized. ``pitch_min_deg`` < 0."""
    roll = _axis(y) * math.radians(roll_limit_deg)
    px = _axis(x)                 # forward (+) pitches down
    pitch = -px * math.radians(-pitch_min_deg) if px > 0 else -px * math.radians(pitch_max_deg)
    return roll, pitch, throttle_of(z)


def heading_hold_wanted(y: float, r: float) -> bool:
    """PX4 Position: the roll and yaw sticks centred enough to hold the course."""
    return abs(_axis(y)) < HDG_HOLD_MAN_INPUT_THRESH and abs(_axis(r)) < HDG_HOLD_MAN_INPUT_THRESH


def altitude_mode_targets(x: float, z: float, climb_max: float, sink_max: float,
                          v_min: float, v_trim: float, v_max: float) -> tuple[float, float]:
    """PX4 Altitude: (climb rate demand m/s, airspeed demand m/s) from the sticks."""
    px = _axis(x)
    climb = -px * (sink_max if px > 0 else climb_max)
    t = throttle_of(z)
    speed = v_min + 2 * t * (v_trim - v_min) if t <= 0.5 else v_trim + (2 * t - 1) * (v_max - v_trim)
    return climb, speed
