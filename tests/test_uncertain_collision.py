"""Collision avoidance that knows the positions are uncertain (GuidanceParams.d_n_sigmas,
docs/sitl.md): the uncertainty each companion publishes (FOLLOW_TARGET position_cov, from
GPS_RAW_INT h_acc), and (19)'s radius of a pair grown by k sqrt(sigma_i^2 + sigma_j^2);
numbers worked out by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from companion.controller import FormationController
from companion.graph import load_graph
from companion.guidance import GuidanceParams, Slot, collision_avoidance, guidance_command
from messages.bus import INVALID, VehicleState, check_state, decode_state, encode_state
from swarm.kernels.compiled_controllers import unsupported

SWARM = "uncertain"
NORTH = np.array([15.0, 0.0, 0.0])


def _state(sysid=2, sigma=0.0, pos=(0.0, 6.0, -100.0)):
    return VehicleState(sysid, 1, 1.8e9, tuple(pos), tuple(NORTH), 47.4, 8.5, 100.0, True, sigma)


def test_the_uncertainty_rides_in_position_cov_and_zero_is_todays_frame():
    got = decode_state(encode_state(_state(sigma=2.1213), SWARM), SWARM)
    assert got.pos_sigma_m == pytest.approx(2.1213, rel=1e-6)   # float32 variance
    # Unknown (0) is the frame as before: position_cov all zeros, as pymavlink makes it.
    frame = encode_state(_state(), SWARM)
    msg = mav.MAVLink(None).parse_char(bytearray(frame))
    assert list(msg.position_cov) == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="pos_sigma_m"):
        encode_state(_state(sigma=-1.0), SWARM)


def test_a_negative_variance_on_the_wire_is_refused():
    frame = bytearray(encode_state(_state(sigma=1.0), SWARM))
    m = mav.MAVLink(None).parse_char(bytearray(frame))
    m.position_cov = [-1.0, -1.0, 0.0]
    bad = mav.MAVLink(None, srcSystem=2, srcComponent=191)
    bad.seq = 1
    assert check_state(bytes(m.pack(bad)), SWARM) == (None, INVALID)


def test_the_pair_radius_changes_the_force_as_19_says():
    # A neighbour 6 m east, fs 1: outside d_N = 5 m no force; with the pair's radius 8 m,
    # (19) gives fs (6 - 8) / 6 * (0, 6, 0) = (0, -2, 0).
    own = np.array([0.0, 0.0, -100.0])
    nbr = np.array([[0.0, 6.0, -100.0]])
    assert collision_avoidance(own, nbr, 1.0, 5.0).tolist() == [0.0, 0.0, 0.0]
    out = guidance_command(own, NORTH, own + [10.0, 0.0, 0.0], NORTH, Slot(10.0), GuidanceParams(),
                           nbr, [NORTH], nbr_d_n_m=[8.0])
    assert out.behaviours_mps2[3].tolist() == pytest.approx([0.0, -2.0, 0.0])


DOC = {"formation": {"d_e_m": 10.0}, "vehicles": [
    {"sysid": 1, "name": "B1"}, {"sysid": 2, "name": "B2", "leader": 1, "az_cmd_deg": 20.0},
    {"sysid": 3, "name": "B3", "leader": 1, "az_cmd_deg": -20.0}]}


def test_the_controller_grows_each_pairs_radius_by_both_uncertainties():
    # d_N 5 m, k = 2, own sigma 1.5 m, peer's 2.0 m: radius 5 + 2 * 2.5 = 10 m, so a peer
    # 9 m away is avoided (and was not at 5 m); off (k = 0) it is not.
    def b2(k):
        c = FormationController(2, load_graph(DOC), GuidanceParams(d_n_sigmas=k), None, 0.5)
        c.on_state(VehicleState(1, 1, 10.0, (20.0, 0.0, -100.0), tuple(NORTH), 0, 0, 100.0))
        c.on_state(VehicleState(3, 1, 10.0, (0.0, 9.0, -100.0), tuple(NORTH), 0, 0, 100.0,
                                True, 2.0))
        return c.update(10.0, np.array([0.0, 0.0, -100.0]), NORTH, pos_sigma_m=1.5)
    on, off = b2(2.0), b2(0.0)
    assert off.guidance.behaviours_mps2[3].tolist() == [0.0, 0.0, 0.0]
    # (19): fs (9 - 10) / 9 * (0, 9, 0) = (0, -1, 0), then a4's own saturation.
    assert on.guidance.behaviours_mps2[3][1] == pytest.approx(-1.0)
    assert unsupported([FormationController(2, load_graph(DOC), GuidanceParams(d_n_sigmas=2.0),
                                            None, 0.5)]) is not None


def test_the_companion_reads_h_acc_as_a_per_axis_sigma():
    from companion.link import AutopilotLink
    link = AutopilotLink.__new__(AutopilotLink)
    msg = mav.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 90, 135, 0, 0, 14, 0, 3000, 3238, 70, 0, 0)
    AutopilotLink._gps_raw(link, msg)
    assert link.pos_sigma_m == pytest.approx(3.0 / math.sqrt(2.0))
    no_fix = mav.MAVLink_gps_raw_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    AutopilotLink._gps_raw(link, no_fix)
    assert link.pos_sigma_m == 0.0
