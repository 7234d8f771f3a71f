"""The formation flight controller of the paper, section 2: four behaviours, (1)-(23).

Pure functions in the local-level NED frame L (messages.frames): numpy arrays in and
out, 3-tuples of floats inside (``Vec``, "geometry" says why). No
clocks, sockets or state: the companion loop and the in-process runner both call
``guidance_command`` with the latest own / leader / neighbour states.

Sign conventions (docs/design.md asks for them beside the code)
----------------------------------------------------------------
- s_LF = s_L - s_F (2): the LEADER relative to the follower.
- The leader's velocity frame vL (8): 1 along v_L, 2 horizontal to the leader's right,
  3 completing the right-handed frame (down when level). [s]^vL = T @ [s]^L (9).
- Az = atan2(y, x) (11), El = atan2(-z, hypot(x, y)) (12) of [s_LF]^vL (docs/design.md errata:
  atan2). So Az > 0 means the leader is seen to the RIGHT of its own velocity line, i.e.
  the follower sits on the leader's LEFT; El > 0 means the leader is above the follower.
  The paper's initial conditions fix the meaning of its commands: B2 starts at east 95,
  west of B1 (east 100), both heading north, so [s_LF]^vL = (20, +5, -10), Az = +14 deg;
  its command is Az_c = +20 deg, so B2 (and B4 behind it) form the LEFT (west) arm of
  the V and B3, B5 (Az_c = -20 deg) the right arm. Users write az_cmd_deg > 0 for "on the
  leader's left", exactly as the paper does.
- Slot: the follower's desired place is s_F = s_L - d_e * u(Az_c, El_c) with
  [u]^vL = (cos El cos Az, cos El sin Az, -sin El).
- (13)-(15): e_Az = (s_LFp x n)/|s_LFp| = (y, -x, 0)/hypot(x, y) in vL. Moving the
  follower by +delta along e_Az changes s_LF by -delta e_Az and Az by +delta/hypot(x, y);
  moving it along e_El = n (down) raises the leader in its view, El grows. So the paper's
  f3 (Az - Az_c) e_Az with f3 > 0 would INCREASE the error. We keep the paper's unit
  vectors and positive config gains and write the term as
      a3 = f3 (Az_c - Az) e_Az + f4 (El_c - El) e_El,      f3, f4 > 0,
  i.e. (13) with the paper's control functions equal to -f3, -f4. The azimuth error is
  wrapped to (-pi, pi]. tests/test_guidance.py proves the direction on hand geometry and
  with a point-mass follower that converges to the slot.

Degenerate inputs give finite output, never NaN:
- |s_LF| -> 0 with d_e = 0 (the main leader on its virtual leader): (1) is computed as
  f1 s - f1 d_e s/|s|, which for d_e = 0 is the linear spring f1 s, smooth through 0;
  the structure term is off when d_e = 0 (a point has no bearing).
- |s_LF| = 0 with d_e > 0: no direction to push along; a1 = 0 there (collision avoidance
  separates the two using the relative velocity).
- leader slower than v_leader_min_mps: its velocity frame (8) is noise, a3 = 0.
- leader straight above/below (hypot(x, y) -> 0): Az is undefined, the azimuth term is
  faded out linearly below az_taper_m of horizontal separation (continuous at 0).
- coincident neighbour: pushed apart along the relative velocity, or not at all if that
  is zero too.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion import law
from messages.config import ConfigError, Section

# Default gains: 15 m/s MAV, 10 m spacing, BTT inner loop settling lateral accel in ~0.5 s
# (bandwidth ~4-8 rad/s). About the slot, with a straight leader, the follower's error is a
# double integrator e'' = -K e - f2 e' (constant f2: (3) is the pure damper f2 v_LF):
#   along the LOS, from (1):   stiffness f1                      -> wn = sqrt(f1)
#   across it, horizontally:   Az moves by delta/(d_e cos El_c), -> wn = sqrt(f3/(d_e cos El_c))
#   vertically (El_c = 0):     El moves by delta/d_e             -> wn = sqrt(f4/d_e)
# All three at wn = 0.4 rad/s (<= 0.5 rad/s, ~10x below the inner loop):
#   f1 = 0.4^2 = 0.16 /s^2, f3 = f4 = 0.16 * 10 = 1.6 m/s^2/rad, and f2 = 0.6 /s gives
#   zeta = f2/(2 wn) = 0.75 on every axis. At d_e = 20 m (leader mode, second rank) the
#   lateral wn drops to 0.28 rad/s, zeta 1.06: slower, still well damped.
# Collision (19): d_N = 5 m is below the V's smallest spacing (B2-B3: 2*10*sin 20 deg =
#   6.8 m, docs/design.md: avoidance must not fight structure); f_s = 1 /s^2 gives 2.5 m/s^2 at
#   half d_N and 5 m/s^2 at contact.
# Caps (22)-(23): 4 / 3 / 3 / 5 m/s^2 for a1..a4 (avoidance gets the most), total 6 m/s^2
#   (~0.6 g of lateral load, a 31 deg bank). The paper's worst initial error (B4, 19.6 m)
#   asks f1 * 19.6 = 3.1 m/s^2, under its cap.


@dataclass(frozen=True)
class Slot:
    """Where a vehicle flies relative to its leader: |s_LF| = d_e, Az_c, El_c of s_LF."""
    d_e_m: float
    az_cmd_rad: float = 0.0
    el_cmd_rad: float = 0.0


SLOT_FRAMES = ("leader_velocity", "leader_path")


# leader_weight's default with slot_frame = "leader_path" (GuidanceParams.from_section).
LEADER_WEIGHT_ON_PATH = 0.0


@dataclass(frozen=True)
class GuidanceParams:
    """Gains and bounds of (1)-(23); per-vehicle d_e / Az_c / El_c live in Slot."""
    f1_per_s2: float = 0.16
    f2_per_s: float = 0.6
    f3_mps2_per_rad: float = 1.6
    f4_mps2_per_rad: float = 1.6
    fs_per_s2: float = 1.0
    d_n_m: float = 5.0
    a_max_mps2: tuple[float, float, float, float] = (4.0, 3.0, 3.0, 5.0)
    a_min_mps2: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    a_total_max_mps2: float = 6.0
    v_leader_min_mps: float = 1.0
    az_taper_m: float = 0.1
    # Not in the paper: feed the leader's acceleration (and the centripetal term of the
    # slot rotating with the leader's velocity frame) forward, so a follower keeps its
    # slot through a turn instead of trailing it (companion.controller estimates both).
    leader_feedforward: bool = False
    # Not in the paper, for formations that turn and for big ones (docs/scenarios.md,
    # "Formations that turn"). slot_frame "leader_velocity" is the paper's (8);
    # "leader_path" puts the slot on the leader's past track (companion.path_slot) and
    # flies to it as a point, stiff in metres. structure_ref_m > 0 scales f3, f4 by
    # d_e / structure_ref_m, so the structure term's lateral stiffness in metres is the
    # same at any distance (0: the paper's constant angle gains). leader_weight > 0
    # blends, by that weight, the main leader's reference (at the composed slot) into a
    # front-mode follower's own leader's: predecessor-and-leader information, against
    # errors adding up down a chain (0: predecessor only, the paper's front mode).
    # Both are on by default, at the paper's own spacing and half and half: on the
    # paper's law a 31-vehicle front-mode V started 3 m back and 2 m out of its slots is
    # still 4.8 m and 14 deg off at its tail after 30 s, a 15-vehicle one 0.51 m at its
    # seventh rank; with these, Vs, echelons and lines of 15 and 31 in either mode are
    # within 0.5 m and 2 deg (tests/test_new_scenario.py). From a scenario file,
    # leader_weight defaults to 0 with slot_frame = "leader_path", where it made turns
    # worse. PAPER holds the paper's law, which the paper's scenarios name.
    slot_frame: str = "leader_velocity"
    path_preview_s: float = 0.5
    structure_ref_m: float = 10.0
    leader_weight: float = 0.5
    # Not in the paper: (19)'s radius for a pair grows by this many combined standard
    # deviations of the two positions, d_N + k sqrt(sigma_i^2 + sigma_j^2) (sigma each
    # vehicle's published 1-sigma horizontal error per axis); 0 = off, the paper's d_N.
    d_n_sigmas: float = 0.0
    # Not in the paper: (19)'s radius about a neighbour grows by what its state's age
    # can hide (companion.law.collision_radius): a_max tau^2 / 2 for a state tau old,
    # a_max the most a neighbour accelerates unseen (the default: a_total_max_mps2's,
    # what its guidance commands at most), plus |v| times the error of the measured age
    # (0: clocks agree, as in lockstep). An instant bus (age 0) keeps the paper's d_N.
    collision_accel_max_mps2: float = 6.0
    collision_clock_error_s: float = 0.0
    # Not in the paper: (19) acts on a pair's closest approach within this many seconds
    # when they are closing (companion.law.collision_avoidance), and a peer is a
    # neighbour if it will come within its radius by then; 0 = off, the paper's (19).
    avoid_horizon_s: float = 0.0

    @classmethod
    def from_section(cls, sec: Section) -> "GuidanceParams":
        """From the [guidance] table; every key optional (defaults above)."""
        d = cls()
        hi = [sec.number(f"a{i}_max_mps2", d.a_max_mps2[i - 1], positive=True) for i in range(1, 5)]
        lo = [sec.number(f"a{i}_min_mps2", d.a_min_mps2[i - 1], lo=0.0) for i in range(1, 5)]
        a_max, a_min = (hi[0], hi[1], hi[2], hi[3]), (lo[0], lo[1], lo[2], lo[3])
        for i in range(4):
            if a_min[i] >= a_max[i]:
                raise ConfigError(f"{sec.where}.a{i + 1}_min_mps2 = {a_min[i]!r}: expected a number "
                                  f"< a{i + 1}_max_mps2 = {a_max[i]!r}")
        slot_frame = sec.string("slot_frame", d.slot_frame, choices=SLOT_FRAMES)
        # On the leader's path the blend costs a turning V its distance, and a third of it
        # brought a follower rejoining after a 3 s link cut 0.22 m from a neighbour in
        # v9_turn's turn (3.33 m without): docs/scenarios.md.
        weight = LEADER_WEIGHT_ON_PATH if slot_frame == "leader_path" else d.leader_weight
        p = cls(
            f1_per_s2=sec.number("f1_per_s2", d.f1_per_s2, lo=0.0),
            f2_per_s=sec.number("f2_per_s", d.f2_per_s, lo=0.0),
            f3_mps2_per_rad=sec.number("f3_mps2_per_rad", d.f3_mps2_per_rad, lo=0.0),
            f4_mps2_per_rad=sec.number("f4_mps2_per_rad", d.f4_mps2_per_rad, lo=0.0),
            fs_per_s2=sec.number("fs_per_s2", d.fs_per_s2, lo=0.0),
            d_n_m=sec.number("d_n_m", d.d_n_m, lo=0.0),
            a_max_mps2=a_max, a_min_mps2=a_min,
            a_total_max_mps2=sec.number("a_total_max_mps2", d.a_total_max_mps2, positive=True),
            v_leader_min_mps=sec.number("v_leader_min_mps", d.v_leader_min_mps, positive=True),
            az_taper_m=sec.number("az_taper_m", d.az_taper_m, positive=True),
            leader_feedforward=sec.boolean("leader_feedforward", d.leader_feedforward),
            slot_frame=slot_frame,
            path_preview_s=sec.number("path_preview_s", d.path_preview_s, lo=0.0, hi=2.0),
            structure_ref_m=sec.number("structure_ref_m", d.structure_ref_m, lo=0.0),
            leader_weight=sec.number("leader_weight", weight, lo=0.0, hi=1.0),
            d_n_sigmas=sec.number("d_n_sigmas", d.d_n_sigmas, lo=0.0, hi=10.0),
            collision_accel_max_mps2=sec.number("collision_accel_max_mps2",
                                                d.collision_accel_max_mps2, lo=0.0, hi=100.0),
            collision_clock_error_s=sec.number("collision_clock_error_s",
                                               d.collision_clock_error_s, lo=0.0, hi=0.5),
            avoid_horizon_s=sec.number("avoid_horizon_s", d.avoid_horizon_s, lo=0.0, hi=10.0),
        )
        sec.check_no_unknown()
        return p


# The paper's law exactly: constant angle gains, each front-mode follower on the one
# ahead only. The paper's scenarios (configs/paper_v5*.toml) write these out.
PAPER = GuidanceParams(structure_ref_m=0.0, leader_weight=0.0)


# ------------------------------------------------------------------ geometry (5)-(12)
# The maths are companion.law's plain functions on 3-tuples of floats (Vec); these take
# and give numpy arrays. Why tuples: a guidance tick is a few hundred operations on
# 3-vectors, and numpy's per-call overhead, paid on a cache that went cold while the
# loop slept, was most of the companion's CPU (docs/references.md, "Costs measured": the
# same maths on floats cost a fifth, hot or cold). Why law: the lockstep runner
# compiles the same functions (swarm.kernels.compiled_law).

Vec = tuple[float, float, float]
Vector = np.ndarray | Vec          # what the public functions take
_ZERO: Vec = (0.0, 0.0, 0.0)


def gains_of(params: GuidanceParams) -> tuple[float, ...]:
    """The gains tuple companion.law's functions take (the order of law.GAINS)."""
    return tuple(float(x) for x in (
        params.f1_per_s2, params.f2_per_s, params.f3_mps2_per_rad, params.f4_mps2_per_rad,
        params.fs_per_s2, *params.a_max_mps2, *params.a_min_mps2, params.a_total_max_mps2,
        params.v_leader_min_mps, params.az_taper_m, params.structure_ref_m,
        params.avoid_horizon_s))


_gains = functools.lru_cache(maxsize=64)(gains_of)     # a tick's params are few and hashable


def _vec(v) -> Vec:
    """Any 3-vector (numpy array, list, tuple) as a tuple of floats."""
    if type(v) is tuple:
        return v
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return float(x), float(y), float(z)


def velocity_frame_dcm(vel_leader_ned_mps: np.ndarray) -> np.ndarray:
    """[T]^{vL L} of (8), from the leader's heading chi (6) and flight path gamma (7)."""
    return np.array(law.velocity_frame(_vec(vel_leader_ned_mps)))


def azimuth_elevation(s_vl) -> tuple[float, float]:
    """Az (11) and El (12) of a vector in the leader velocity frame (atan2, docs/design.md errata)."""
    return law.azimuth_elevation(_vec(s_vl))


def slot_vector(slot: Slot) -> np.ndarray:
    """[s_LF]^vL of a vehicle sitting in its slot: inverse of (11)-(12) at |s| = d_e."""
    ca, sa = math.cos(slot.az_cmd_rad), math.sin(slot.az_cmd_rad)
    ce, se = math.cos(slot.el_cmd_rad), math.sin(slot.el_cmd_rad)
    return slot.d_e_m * np.array([ce * ca, ce * sa, -se])


def slot_from_vector(s_vl: np.ndarray) -> Slot:
    """The Slot whose slot_vector is s_vl (d_e = |s|, Az, El by (11)-(12))."""
    x, y, z = _vec(s_vl)
    az, el = law.azimuth_elevation((x, y, z))
    return Slot(law.norm3(x, y, z), az, el)


wrap_pi = law.wrap_pi                   # messages.frames': the one angle wrap


# ----------------------------------------------------------------------- behaviours

def distance_adjustment(pos_leader_ned_m: np.ndarray, pos_ned_m: np.ndarray,
                        d_e_m: float, f1_per_s2: float) -> np.ndarray:
    """a1 (1): along s_LF with magnitude f1 (|s_LF| - d_e), s_LF by (2)."""
    s = law.sub(_vec(pos_leader_ned_m), _vec(pos_ned_m))
    return np.array(law.distance_adjustment(s, d_e_m, f1_per_s2))


def velocity_alignment(vel_leader_ned_mps: np.ndarray, vel_ned_mps: np.ndarray,
                       f2_per_s: float) -> np.ndarray:
    """a2 (3) with a constant gain: f2(|v|) v/|v| = f2 v_LF, v_LF by (4); no division."""
    return np.array(law.velocity_alignment(_vec(vel_leader_ned_mps), _vec(vel_ned_mps), f2_per_s))


def structure_forming(pos_leader_ned_m: np.ndarray, pos_ned_m: np.ndarray,
                      vel_leader_ned_mps: np.ndarray, slot: Slot, params: GuidanceParams) -> np.ndarray:
    """a3 (13)-(18), signed so it reduces the angle errors (module docstring)."""
    vl = _vec(vel_leader_ned_mps)
    s = law.sub(_vec(pos_leader_ned_m), _vec(pos_ned_m))
    return np.array(law.structure_forming(s, vl, law.velocity_frame(vl), slot.d_e_m,
                                          slot.az_cmd_rad, slot.el_cmd_rad, _gains(params)))


def _rows(a) -> list:
    """Neighbour rows (an (N, 3) array, a list of 3-vectors, or one 3-vector) as a list."""
    if isinstance(a, np.ndarray):
        return np.asarray(a, float).reshape(-1, 3).tolist()
    return list(a)


def collision_avoidance(pos_ned_m: np.ndarray, nbr_pos_ned_m: np.ndarray, fs_per_s2: float,
                        d_n_m: float, vel_ned_mps: np.ndarray | None = None,
                        nbr_vel_ned_mps: np.ndarray | None = None,
                        horizon_s: float = 0.0) -> np.ndarray:
    """a4 (19)-(20): sum over neighbours closer than d_N of f_s (|s| - d_N) s/|s|.

    |s| < d_N makes the factor negative, so each term points away from the neighbour:
    repulsive only, as the paper says. Neighbour arrays are (N, 3), N may be 0; without
    velocities a coincident neighbour pushes nothing.
    """
    nbr = _rows(nbr_pos_ned_m)
    if vel_ned_mps is None or nbr_vel_ned_mps is None:
        vel, nvel = _ZERO, [_ZERO] * len(nbr)       # no relative velocity: no push
    else:
        vel, nvel = _vec(vel_ned_mps), _rows(nbr_vel_ned_mps)
    return np.array(law.collision_avoidance(_vec(pos_ned_m), vel, nbr, nvel,
                                            [float(d_n_m)] * len(nbr), len(nbr), fs_per_s2,
                                            horizon_s))


def saturate(a: np.ndarray, a_max: float, a_min: float = 0.0) -> np.ndarray:
    """(22)-(23) as docs/design.md reads them: keep the direction, clamp |a| to a_max, and give
    zero below the dead band a_min."""
    return np.array(law.saturate(_vec(np.asarray(a, float)), a_max, a_min))


# ------------------------------------------------------------------------- the sum

@dataclass(frozen=True)
class GuidanceOutput:
    """The command of (21) and what went into it (for status and logs).

    a_ned_mps2: the command after the total bound; behaviours_mps2: (4, 3), rows a1..a4
    after their own saturation; dist_m, az_rad, el_rad: |s_LF|, Az, El of the leader
    (NaN-free; Az/El are 0 where undefined).
    """
    a_ned_mps2: np.ndarray
    behaviours_mps2: np.ndarray
    dist_m: float
    az_rad: float
    el_rad: float


def guidance_command(pos_ned_m: Vector, vel_ned_mps: Vector,
                     pos_leader_ned_m: Vector, vel_leader_ned_mps: Vector,
                     slot: Slot, params: GuidanceParams,
                     nbr_pos_ned_m: np.ndarray | Sequence[Vector] | None = None,
                     nbr_vel_ned_mps: np.ndarray | Sequence[Vector] | None = None,
                     a_ff_ned_mps2: Vector | None = None,
                     nbr_d_n_m: Sequence[float] | None = None) -> GuidanceOutput:
    """a = sat(a1) + sat(a2) + sat(a3) + sat(a4) (21)-(23), then |a| <= a_total_max
    (companion.law.command).

    For the main leader, pass the virtual leader's state (companion.trajectory) and
    Slot(0.0): (1) is then a linear spring onto the trajectory point. a_ff_ned_mps2 is an
    optional feedforward added to the sum before the total bound (not in the paper): the
    virtual leader's own acceleration, so the main leader tracks turns without lag.
    ``nbr_d_n_m``: each neighbour's own radius (GuidanceParams.d_n_sigmas), or None:
    the paper's d_N for all.
    """
    pos, vel = _vec(pos_ned_m), _vec(vel_ned_mps)
    nbr = [] if nbr_pos_ned_m is None else _rows(nbr_pos_ned_m)
    k = len(nbr)
    # Without their velocities a coincident neighbour pushes nothing (no relative one).
    nvel = [vel] * k if nbr_vel_ned_mps is None else _rows(nbr_vel_ned_mps)
    radii = [params.d_n_m] * k if nbr_d_n_m is None else nbr_d_n_m
    ff = _ZERO if a_ff_ned_mps2 is None else _vec(a_ff_ned_mps2)
    total, beh, dist, az, el = law.command(
        pos, vel, _vec(pos_leader_ned_m), _vec(vel_leader_ned_mps),
        slot.d_e_m, slot.az_cmd_rad, slot.el_cmd_rad, ff, nbr, nvel, radii, k, _gains(params))
    return GuidanceOutput(np.array(total), np.array(beh), dist, az, el)
