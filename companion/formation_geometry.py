"""Formation-error geometry over many samples at once: the reports' side of (5)-(12).

The law itself works on one vehicle's 3-tuples (companion.law); the metrics, the live
view, the progress lines and the Foxglove export look at whole logs and fleets, where a
Python call per sample cost a 101-vehicle report over a second. These are the same
formulas over (N, 3) rows, each tested against companion.law's plain function
(tests/test_formation_geometry.py); the angle wrap is messages.frames.wrap_pi itself.
"""
from __future__ import annotations

import numpy as np

from messages import frames


def velocity_frames(vel_ned_mps: np.ndarray) -> np.ndarray:
    """[T]^{vL L} of (8) for each row's leader velocity: (N, 3, 3)."""
    vel = np.asarray(vel_ned_mps, float).reshape(-1, 3)
    u, v, w = vel[:, 0], vel[:, 1], vel[:, 2]
    chi, gamma = np.arctan2(v, u), np.arctan2(-w, np.hypot(u, v))          # (6), (7)
    cc, sc, cg, sg = np.cos(chi), np.sin(chi), np.cos(gamma), np.sin(gamma)
    T = np.empty((len(u), 3, 3))
    T[:, 0, 0], T[:, 0, 1], T[:, 0, 2] = cg * cc, cg * sc, -sg
    T[:, 1, 0], T[:, 1, 1], T[:, 1, 2] = -sc, cc, 0.0
    T[:, 2, 0], T[:, 2, 1], T[:, 2, 2] = sg * cc, sg * sc, cg
    return T


_wrap_each = np.frompyfunc(frames.wrap_pi, 1, 1)


def wrap_pi(angle_rad):
    """messages.frames.wrap_pi over an array, element by element: the one angle wrap
    (a 101-vehicle minute of samples, 300,000 of them, costs about 0.1 s)."""
    return np.asarray(_wrap_each(np.asarray(angle_rad, float)), float)


def relative_to_leader(pos_leader_ned_m: np.ndarray, pos_ned_m: np.ndarray,
                vel_leader_ned_mps: np.ndarray):
    """Each row's s_LF = p_L - p_F (2) seen from its leader's velocity frame (8)-(10):
    (|s_LF|, Az (11), El (12), the frames (N, 3, 3)); Az > 0 is the follower on the
    leader's left (companion.guidance's sign conventions)."""
    T = velocity_frames(vel_leader_ned_mps)
    s_lf = np.asarray(pos_leader_ned_m, float).reshape(-1, 3) - np.asarray(pos_ned_m, float).reshape(-1, 3)
    s_vl = np.einsum("nij,nj->ni", T, s_lf)
    az = np.arctan2(s_vl[:, 1], s_vl[:, 0])
    el = np.arctan2(-s_vl[:, 2], np.hypot(s_vl[:, 0], s_vl[:, 1]))
    return np.linalg.norm(s_lf, axis=1), az, el, T


def slot_points(pos_leader_ned_m: np.ndarray, frames: np.ndarray, s_vl: np.ndarray) -> np.ndarray:
    """Where each follower sits in its slot: p_L - [T]^T s_LF, s_LF given in the leader's
    velocity frame (guidance.slot_vector), one for all rows or one per row."""
    s = np.broadcast_to(np.asarray(s_vl, float), (len(frames), 3))
    return np.asarray(pos_leader_ned_m, float).reshape(-1, 3) - np.einsum("nji,nj->ni", frames, s)


def slot_errors(dist_m, az_rad, el_rad, d_e_m, az_cmd_rad, el_cmd_rad):
    """The signed errors against the slot: distance |s_LF| - d_e (m), azimuth Az - Az_c
    wrapped to (-pi, pi] and elevation El - El_c (rad)."""
    return (np.asarray(dist_m) - d_e_m, wrap_pi(np.asarray(az_rad) - az_cmd_rad),
            np.asarray(el_rad) - el_cmd_rad)
