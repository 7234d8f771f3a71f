"""messages.mavlink_profile: the numbers both sides share, checked against the MAVLink
and PX4 definitions they come from (worked out by hand, not read back from the module)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from messages import mavlink_profile as mp


def test_setpoint_mask_ignores_position_velocity_yaw_only():
    ignore = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
              | mav.POSITION_TARGET_TYPEMASK_Z_IGNORE | mav.POSITION_TARGET_TYPEMASK_VX_IGNORE
              | mav.POSITION_TARGET_TYPEMASK_VY_IGNORE | mav.POSITION_TARGET_TYPEMASK_VZ_IGNORE
              | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
              | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
    assert mp.SETPOINT_TYPE_MASK == ignore == 3135
    assert mp.SETPOINT_FRAME == 1


def test_ports_and_ids_follow_px4_sitl():
    assert [mp.companion_port(k) for k in (1, 2, 10)] == [14540, 14541, 14549]
    assert mp.GCS_PORT == 14550 and mp.AUTOPILOT_COMPID == 1 and mp.COMPANION_COMPID == 191
    with pytest.raises(ValueError):
        mp.companion_port(0)


def test_px4_custom_mode_layout():
    # AUTO (4) / LOITER (3): 4 << 16 | 3 << 24 = 0x03040000; OFFBOARD: 6 << 16.
    assert mp.encode_px4_custom_mode(mp.HOLD_MODE) == 0x03040000 == 50593792
    assert mp.encode_px4_custom_mode(mp.OFFBOARD_MODE) == 0x00060000
    assert mp.decode_px4_custom_mode(0x03040000) == mp.HOLD_MODE
    assert mp.is_offboard(mp.decode_px4_custom_mode(0x00060000))
    assert not mp.is_hold(mp.decode_px4_custom_mode(0x04040000))   # AUTO/MISSION


def _sp(**kw):
    base = dict(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=1,
                type_mask=3135, x=0, y=0, z=0, vx=0, vy=0, vz=0, afx=1.0, afy=2.0, afz=-0.5,
                yaw=0, yaw_rate=0)
    base.update(kw)
    return mav.MAVLink_set_position_target_local_ned_message(**base)


def test_validate_accepts_the_profile_and_returns_the_vector():
    check = mp.validate_setpoint(_sp())
    assert check.reason is None
    np.testing.assert_array_equal(check.accel_ned_mps2, [1.0, 2.0, -0.5])


@pytest.mark.parametrize("kw, word", [
    (dict(coordinate_frame=mav.MAV_FRAME_BODY_NED), "frame"),
    (dict(coordinate_frame=mav.MAV_FRAME_LOCAL_OFFSET_NED), "frame"),
    (dict(type_mask=0x0DF8), "type_mask"),            # position only
    (dict(type_mask=3135 | 512), "type_mask"),        # FORCE set
    (dict(afx=math.nan), "finite"),
    (dict(afy=math.inf), "finite"),
    (dict(afz=-1e6), "magnitude"),
])
def test_validate_refuses_with_a_reason(kw, word):
    check = mp.validate_setpoint(_sp(**kw))
    assert check.accel_ned_mps2 is None and word in check.reason


def test_encode_round_trips_through_the_wire():
    a = [0.5, -3.0, 0.25]
    buf = mp.encode_setpoint(a, 1234, target_system=7).pack(mav.MAVLink(None, 7, 191))
    (msg,) = mav.MAVLink(None, 7, 1).parse_buffer(buf)
    assert (msg.type_mask, msg.coordinate_frame, msg.target_system, msg.target_component) == \
        (3135, 1, 7, 1)
    np.testing.assert_allclose(mp.validate_setpoint(msg).accel_ned_mps2, a, rtol=1e-6)
    with pytest.raises(ValueError):
        mp.encode_setpoint([math.nan, 0, 0], 0, 1)


def test_default_rates_give_the_companion_30_hz_or_more_of_state():
    for name in ("ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"):
        assert mp.COMPANION_STREAM_RATES_HZ[name] >= 30.0
    assert mp.COMPANION_STREAM_RATES_HZ["HEARTBEAT"] == 1.0
    assert set(mp.GCS_STREAM_RATES_HZ) == set(mp.COMPANION_STREAM_RATES_HZ)


@pytest.mark.parametrize("seq", [0, 1, 255])
def test_unsigned_frames_are_the_encoded_messages_packed_by_pymavlink(seq):
    """setpoint_frame and attitude_target_frame (the companion's 50 Hz path, no message
    object) against encode_* packed by pymavlink with that sequence number."""
    src = mav.MAVLink(None, 3, 191)
    src.seq = seq
    a = np.array([0.25, -1.5, 3.0])
    assert mp.setpoint_frame(a, 123456, 3, 1, seq, 3, 191) == bytes(
        mp.encode_setpoint(a, 123456, 3, 1).pack(src))
    assert mp.attitude_target_frame(0.3, -0.1, 0.6, 99, 3, 1, seq, 3, 191) == bytes(
        mp.encode_attitude_target(0.3, -0.1, 0.6, 99, 3, 1).pack(src))


def test_unsigned_frames_refuse_what_the_encoders_refuse():
    with pytest.raises(ValueError, match="not finite"):
        mp.setpoint_frame([math.nan, 0.0, 0.0], 1, 3, 1, 0, 3, 191)
    with pytest.raises(ValueError, match="100"):
        mp.setpoint_frame([101.0, 0.0, 0.0], 1, 3, 1, 0, 3, 191)
    with pytest.raises(ValueError, match="not finite"):
        mp.attitude_target_frame(0.1, math.inf, 0.5, 1, 3, 1, 0, 3, 191)
