"""swarm.report.logs.read_track on hand-made tlogs: every kind of frame a log can hold (unsigned
MAVLink 2 with zero-truncated payloads, MAVLink 1, signed, a bad CRC, another vehicle's,
a repeat from the second link, a torn last record), checked against numbers worked out
here: positions from pymap3d (not messages.frames), stamps from the records."""
from __future__ import annotations

import struct

import numpy as np
import pymap3d
import pytest
from pymavlink.dialects.v10 import common as mav1
from pymavlink.dialects.v20 import common as mav

from companion.fix import Origin
from swarm.report.logs import read_track

ORIGIN = Origin(47.397742, 8.545594, 0.0)
EPOCH_US = 1_767_225_600_000_000


def _gpi(boot_ms, lat_e7, lon_e7, alt_mm, vx=0, vy=0, vz=0):
    return mav.MAVLink_global_position_int_message(boot_ms, lat_e7, lon_e7, alt_mm, 0, vx, vy, vz, 0)


def _sp(boot_ms, afx, afy, afz, mask=0x0C3F):
    return mav.MAVLink_position_target_local_ned_message(boot_ms, 1, mask, 0, 0, 0, 0, 0, 0,
                                                         afx, afy, afz, 0, 0)


def _record(t_us: int, frame: bytes) -> bytes:
    return struct.pack(">Q", EPOCH_US + t_us) + frame


def test_read_track_decodes_every_kind_of_frame_as_pymavlink_does(tmp_path):
    me = mav.MAVLink(None, srcSystem=2, srcComponent=1)
    other = mav.MAVLink(None, srcSystem=3, srcComponent=1)
    signer = mav.MAVLink(None, srcSystem=2, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.link_id = 1
    signer.signing.sign_outgoing = True
    v1 = mav1.MAVLink(None, srcSystem=2, srcComponent=1)
    lat0, lon0 = 473_977_420, 85_455_940          # the origin, 1e-7 deg
    bad = bytearray(_gpi(400, lat0, lon0, 50_000).pack(me))
    bad[-1] ^= 0xFF                                 # CRC broken
    data = b"".join([
        _record(0, mav.MAVLink_system_time_message(EPOCH_US, 20_000).pack(me)),
        # At the origin, 100 m up, 1.5 m/s north, 0.2 m/s west, 1 m/s up (cm/s).
        _record(20_000, _gpi(100, lat0, lon0, 100_000, 150, -20, -100).pack(me)),
        _record(20_000, _gpi(100, lat0 + 1000, lon0, 1, 0, 0, 0).pack(me)),   # 2nd link: kept once
        _record(40_000, _gpi(200, lat0, lon0, 0).pack(other)),               # another vehicle
        # Zero-truncated on the wire: lat, lon, alt and all after 0 -> 0, not the origin.
        _record(60_000, _gpi(300, 0, 0, 0).pack(me)),
        _record(80_000, bytes(bad)),
        _record(100_000, _gpi(500, lat0, lon0, 200_000).pack(signer)),       # signed: read
        _record(120_000, mav1.MAVLink_global_position_int_message(
            600, lat0, lon0, 300_000, 0, 0, 0, 0, 0).pack(v1)),              # MAVLink 1: read
        _record(140_000, _sp(300, 0.5, -1.25, 2.0).pack(me)),
        _record(140_000, _sp(300, 9.0, 9.0, 9.0).pack(me)),                 # repeat: first kept
        _record(160_000, _sp(350, 1.0, 1.0, 1.0, mask=0x0DFF).pack(me)),    # not acceleration
        _record(180_000, _sp(400, 0.0, 0.0, -0.75).pack(me)),
    ])
    path = tmp_path / "vehicle_2.tlog"
    path.write_bytes(data + _record(200_000, _gpi(700, lat0, lon0, 1).pack(me))[:-5])  # torn
    tr = read_track(path, 2, ORIGIN)
    assert tr.bad_frames == 1
    assert tr.t_s.tolist() == [0.02, 0.06, 0.1, 0.12]
    expected = [pymap3d.geodetic2ned(lat, lon, alt, 47.397742, 8.545594, 0.0)
                for lat, lon, alt in ((47.397742, 8.545594, 100.0), (0.0, 0.0, 0.0),
                                      (47.397742, 8.545594, 200.0), (47.397742, 8.545594, 300.0))]
    assert np.allclose(tr.pos_ned_m, expected, atol=1e-6)
    assert tr.pos_ned_m[0] == pytest.approx([0.0, 0.0, -100.0], abs=1e-9)
    assert tr.vel_ned_mps[0] == pytest.approx([1.5, -0.2, -1.0], abs=1e-12)
    assert tr.sp_t_s.tolist() == [0.14, 0.18]
    assert tr.sp_accel_ned_mps2.tolist() == [[0.5, -1.25, 2.0], [0.0, 0.0, -0.75]]
    # Every vehicle's rows (sysid None): the other vehicle's fix at 200 ms too, and the
    # run's start given: times from it.
    everyone = read_track(path, None, ORIGIN, start_us=EPOCH_US - 1_000_000)
    assert everyone.t_s.tolist() == [1.02, 1.04, 1.06, 1.1, 1.12]


def test_read_track_of_an_empty_log(tmp_path):
    path = tmp_path / "vehicle_1.tlog"
    path.write_bytes(b"")
    tr = read_track(path, 1, ORIGIN)
    assert tr.t_s.shape == (0,) and tr.pos_ned_m.shape == (0, 3) and tr.sp_accel_ned_mps2.shape == (0, 3)
