"""The paper's law (1)-(23) and the controller's decision rules, written once.

Plain Python on floats and 3-tuples of floats: the companion process runs these
functions as they are (companion.guidance, companion.controller), and the lockstep
runner compiles the very same functions with numba (swarm.kernels.compiled_law rebinds this
module's globals to their compiled twins; messages.frames.wrap_pi, the one angle wrap,
is compiled as it is), so there is no second copy of the law to keep in step. That
fixes what may appear here: float arithmetic, ``%``, ``min``, ``max``, ``abs``,
``math.sqrt``, ``atan2``, ``sin`` and ``cos`` (the C library's, in CPython and in numba
alike), tuples and indexing. Norms are written as square roots of sums of squares
because ``math.hypot`` is CPython's own correctly rounded algorithm in Python and the C
library's in numba: the two differ in the last bit on about one call in two hundred,
and then so would a decision. With that, a compiled call returns the plain call's
floats bit for bit (tests/test_compiled_law.py checks it).

Frames, signs and the degenerate cases are companion.guidance's module docstring's.
``gains`` is the tuple guidance.gains_of(params) makes, in the order GAINS names.
"""
from __future__ import annotations

import math

from messages.frames import wrap_pi

EPS_M = 1e-9

# The order of the gains tuple (guidance.gains_of): one homogeneous tuple of floats
# compiles to one argument, where fifteen scalars would be fifteen.
GAINS = ("f1_per_s2", "f2_per_s", "f3_mps2_per_rad", "f4_mps2_per_rad", "fs_per_s2",
         "a1_max_mps2", "a2_max_mps2", "a3_max_mps2", "a4_max_mps2",
         "a1_min_mps2", "a2_min_mps2", "a3_min_mps2", "a4_min_mps2",
         "a_total_max_mps2", "v_leader_min_mps", "az_taper_m", "structure_ref_m",
         "avoid_horizon_s")


# ----------------------------------------------------------------- geometry (5)-(12)

def norm3(x, y, z):
    """|(x, y, z)|."""
    return math.sqrt(x * x + y * y + z * z)


def hypot2(x, y):
    """|(x, y)|."""
    return math.sqrt(x * x + y * y)


def course_and_flight_path(vel):
    """Heading chi (6) and flight-path angle gamma (7) of a NED velocity (atan2 for
    (6): the paper's erratum, docs/design.md)."""
    u, v, w = vel
    return math.atan2(v, u), math.atan2(-w, hypot2(u, v))


def velocity_frame(vel):
    """The rows of [T]^{vL L} (8), from the leader velocity's chi (6) and gamma (7)."""
    chi, gamma = course_and_flight_path(vel)
    cc, sc, cg, sg = math.cos(chi), math.sin(chi), math.cos(gamma), math.sin(gamma)
    return (cg * cc, cg * sc, -sg), (-sc, cc, 0.0), (sg * cc, sg * sc, cg)


def rotate(T, v):
    """T @ v."""
    (a, b, c), (d, e, f), (g, h, i) = T
    x, y, z = v
    return a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z


def rotate_back(T, v):
    """T.T @ v (T is a rotation: its inverse)."""
    (a, b, c), (d, e, f), (g, h, i) = T
    x, y, z = v
    return a * x + d * y + g * z, b * x + e * y + h * z, c * x + f * y + i * z


def azimuth_elevation(s_vl):
    """Az (11) and El (12) of a vector in the leader velocity frame."""
    x, y, z = s_vl
    return math.atan2(y, x), math.atan2(-z, hypot2(x, y))


def sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


# ----------------------------------------------------------------------- behaviours

def distance_adjustment(s, d_e_m, f1):
    """a1 (1) for s = s_LF (2): f1 (|s| - d_e) s/|s|, written f1 s - f1 d_e s/|s| so that
    d_e = 0 is the linear spring, smooth through 0; zero at |s| = 0 with d_e > 0."""
    sx, sy, sz = s
    if d_e_m > 0.0:
        r = norm3(sx, sy, sz)
        if r < EPS_M:
            return 0.0, 0.0, 0.0
        k = f1 * d_e_m / r
        return f1 * sx - k * sx, f1 * sy - k * sy, f1 * sz - k * sz
    return f1 * sx, f1 * sy, f1 * sz


def velocity_alignment(vel_leader, vel, f2):
    """a2 (3) with a constant gain: f2 v_LF, v_LF by (4)."""
    dx, dy, dz = sub(vel_leader, vel)
    return f2 * dx, f2 * dy, f2 * dz


def structure_forming(s, vel_leader, T, d_e_m, az_cmd_rad, el_cmd_rad, gains):
    """a3 (13)-(18), signed so that it reduces the angle errors; s = s_LF in L, T the
    leader's velocity frame."""
    f3, f4, v_min, taper, ref_m = gains[2], gains[3], gains[14], gains[15], gains[16]
    u, v, w = vel_leader
    if d_e_m <= 0.0 or norm3(u, v, w) < v_min:
        return 0.0, 0.0, 0.0
    s_vl = rotate(T, s)                                                        # (9)-(10)
    x, y, z = s_vl
    az, el = azimuth_elevation(s_vl)                                           # (11)-(12)
    h = hypot2(x, y)                   # |s_LFp|, the projection (14) on the tangential plane
    # An angle error e at distance d is d*e metres: gains scaled by d_e keep the pull per
    # metre of the slot the same at every distance (GuidanceParams.structure_ref_m).
    k = d_e_m / ref_m if ref_m > 0.0 else 1.0
    a_x = a_y = 0.0
    if h > EPS_M:
        # (15): e_Az = s_LFp x n = (y, -x, 0) / h, faded out below az_taper_m
        g = min(1.0, h / taper) * k * f3 * wrap_pi(az_cmd_rad - az) / h
        a_x, a_y = g * y, -g * x
    a_z = min(1.0, norm3(x, y, z) / taper) * k * f4 * (el_cmd_rad - el)       # (16): e_El = n
    return rotate_back(T, (a_x, a_y, a_z))                                     # (17)-(18)


def closest_approach(s, dv, horizon_s):
    """Where a neighbour at s (from us) moving at dv relative to us comes closest within
    horizon_s: s + dv t*, t* = -(s . dv) / |dv|^2 clipped to [0, horizon_s]; s itself
    for a pair that is not closing (t* <= 0) or not moving apart at all."""
    m2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]
    if m2 < EPS_M:
        return s
    t = -(s[0] * dv[0] + s[1] * dv[1] + s[2] * dv[2]) / m2
    if t <= 0.0:
        return s
    t = min(t, horizon_s)
    return s[0] + dv[0] * t, s[1] + dv[1] * t, s[2] + dv[2] * t


def near_ahead(a, vel_a, b, vel_b, d_n_m, horizon_s):
    """``near`` now, or at the pair's closest approach within horizon_s (0: now only)."""
    if near(a, b, d_n_m):
        return True
    if horizon_s <= 0.0:
        return False
    s = closest_approach(sub(a, b), sub(vel_a, vel_b), horizon_s)
    return norm3(s[0], s[1], s[2]) < d_n_m


def collision_avoidance(pos, vel, nbr_pos, nbr_vel, nbr_d_n_m, n, fs, horizon_s):
    """a4 (19)-(20) over the first n neighbours (rows of nbr_pos / nbr_vel, each with its
    own radius nbr_d_n_m[j]; the paper's d_N for all unless GuidanceParams.d_n_sigmas):
    f_s (|s| - d_N) s/|s| for each closer than its d_N, repulsive only. A coincident
    neighbour is pushed off along the relative velocity (it, doing the same, the other
    way), or not at all if that is zero too.

    With horizon_s > 0 (not in the paper: GuidanceParams.avoid_horizon_s) s is the
    pair's closest approach within that horizon (``closest_approach``) instead of where
    the neighbour is now: a pair closing at 5 m/s is pushed apart, sideways to their
    closing, a second before (19) would see it inside d_N, when f_s times what is left
    of d_N is too little to stop it. A pair not closing is (19)'s as it is."""
    ax = ay = az = 0.0
    if fs == 0.0:
        return ax, ay, az
    px, py, pz = pos
    for j in range(n):
        d_n_m = nbr_d_n_m[j]
        sx, sy, sz = nbr_pos[j][0] - px, nbr_pos[j][1] - py, nbr_pos[j][2] - pz  # (20)
        if horizon_s > 0.0:
            sx, sy, sz = closest_approach((sx, sy, sz), sub(nbr_vel[j], vel), horizon_s)
        r = norm3(sx, sy, sz)
        if r >= d_n_m:                                                         # not in N_F
            continue
        if r > EPS_M:
            k = fs * (r - d_n_m) / r                                           # (19)
            ax, ay, az = ax + k * sx, ay + k * sy, az + k * sz
        else:
            dx, dy, dz = nbr_vel[j][0] - vel[0], nbr_vel[j][1] - vel[1], nbr_vel[j][2] - vel[2]
            m = norm3(dx, dy, dz)
            if m > EPS_M:
                k = fs * (0.0 - d_n_m) / m
                ax, ay, az = ax + k * dx, ay + k * dy, az + k * dz
    return ax, ay, az


def saturate(a, a_max, a_min):
    """(22)-(23) as docs/design.md reads them: the direction kept, |a| clamped to a_max,
    zero at or below the dead band a_min."""
    m = norm3(a[0], a[1], a[2])
    if m <= a_min:
        return 0.0, 0.0, 0.0
    if m > a_max:
        k = a_max / m
        return a[0] * k, a[1] * k, a[2] * k
    return a


def command(pos, vel, ref_pos, ref_vel, d_e_m, az_cmd_rad, el_cmd_rad, a_ff,
            nbr_pos, nbr_vel, nbr_d_n_m, n_nbr, gains):
    """(21): sat(a1) + sat(a2) + sat(a3) + sat(a4) + a_ff, then |a| <= a_total_max.

    Returns (a, (a1, a2, a3, a4) each after its saturation, |s_LF|, Az, El of the
    reference); a_ff is a feedforward added before the total bound (not in the paper;
    zeros for none)."""
    T = velocity_frame(ref_vel)                                                # (5)-(8)
    s = sub(ref_pos, pos)                                                      # (2)
    b1 = saturate(distance_adjustment(s, d_e_m, gains[0]), gains[5], gains[9])
    b2 = saturate(velocity_alignment(ref_vel, vel, gains[1]), gains[6], gains[10])
    b3 = saturate(structure_forming(s, ref_vel, T, d_e_m, az_cmd_rad, el_cmd_rad, gains),
                  gains[7], gains[11])
    b4 = saturate(collision_avoidance(pos, vel, nbr_pos, nbr_vel, nbr_d_n_m, n_nbr, gains[4],
                                      gains[17]),
                  gains[8], gains[12])
    total = saturate((b1[0] + b2[0] + b3[0] + b4[0] + a_ff[0],
                      b1[1] + b2[1] + b3[1] + b4[1] + a_ff[1],
                      b1[2] + b2[2] + b3[2] + b4[2] + a_ff[2]), gains[13], 0.0)
    s_vl = rotate(T, s)
    az, el = azimuth_elevation(s_vl)
    return total, (b1, b2, b3, b4), norm3(s_vl[0], s_vl[1], s_vl[2]), az, el


# ------------------------------------------------------------------ decision rules

def live(time_utc_s, state_time_utc_s, max_age_s):
    """A peer's state is live if it is at most max_age_s older or newer than our fix (as
    far ahead of our clock is a peer on a wrong clock, not a fresh state)."""
    return abs(time_utc_s - state_time_utc_s) <= max_age_s


def state_age(time_utc_s, state_time_utc_s, max_age_s):
    """A peer state's age at our time, clipped to +-max_age_s (the range of a live one;
    negative for a state newer than our fix)."""
    return min(max(time_utc_s - state_time_utc_s, -max_age_s), max_age_s)


def dead_reckoned(time_utc_s, state_time_utc_s, pos, vel, turn_rate_rps, max_age_s):
    """A peer's position brought to our time as the coordinated turn its state reports
    (``predicted`` at its turn_rate_rps: pos + vel * age in straight flight), the age
    clipped to +-max_age_s (backwards too: a state newer than our fix taken as it is
    would put the peer V * age ahead of where it is at our time)."""
    age = state_age(time_utc_s, state_time_utc_s, max_age_s)
    return predicted(pos, vel, turn_rate_rps, age)[0]


def collision_radius(d_n_m, age_s, vel, accel_max_mps2, clock_error_s):
    """(19)'s radius about a neighbour dead-reckoned from a state age_s old: d_N grown by
    what that age can hide, so that the neighbour's true position is inside the grown
    circle whenever it is inside d_N of the predicted one:

        r = d_N + a_max tau^2 / 2 + |v| eps,        tau = |age_s|

    Why this form. Dead reckoning (dead_reckoned) carries the state's position on at its
    velocity, along the turn it reports: p + v tau when straight. The neighbour's true
    position is that plus the double integral over the age of its acceleration beyond
    that turn's (zero in a steady turn; rolling out, the turn's own centripetal one), so
    with that bounded by a_max (accel_max_mps2: what its guidance commands at most,
    a_total_max_mps2; a turn reversed within the age could double it) the prediction is
    off by at most a_max tau^2 / 2, in any direction:
    0.12 m at 0.2 s, 0.75 m at max_state_age_s = 0.5 s, for 6 m/s^2. The age itself is
    measured (our fix's UTC against the sender's stamp), so the bus's jitter costs
    nothing of its own beyond the age it adds; only an error eps in that measurement
    (clock_error_s: the stamps' clocks' disagreement and the wire's millisecond
    rounding) moves the neighbour along its velocity, |v| eps. Our own position is our
    fix's, not predicted. The sender's reported position error is d_n_m's own growth
    (GuidanceParams.d_n_sigmas), added before this. At age 0 with eps = 0 the margin is
    0.0 and r is d_N exactly, bit for bit: an instant bus flies the paper's (19)."""
    tau = abs(age_s)
    margin = 0.5 * accel_max_mps2 * tau * tau
    if clock_error_s > 0.0:
        margin = margin + norm3(vel[0], vel[1], vel[2]) * clock_error_s
    return d_n_m + margin


def course_rate(vel_then, vel_now, dt_s, v_min_mps):
    """The horizontal course's rate of change (rad/s, positive turning right: clockwise
    seen from above, as NED's course grows) between two velocities dt_s apart; zero
    when either is slower than v_min_mps horizontally (no course to speak of)."""
    if dt_s <= 0.0 or hypot2(vel_then[0], vel_then[1]) < v_min_mps or \
            hypot2(vel_now[0], vel_now[1]) < v_min_mps:
        return 0.0
    turn = wrap_pi(math.atan2(vel_now[1], vel_now[0]) - math.atan2(vel_then[1], vel_then[0]))
    return turn / dt_s


def predicted(pos, vel, turn_rate_rps, dt_s):
    """Position and velocity dt_s later for a coordinated turn: constant speed, the
    horizontal velocity turning at turn_rate_rps, the climb rate held. Exact for a
    steady turn and for straight flight (turn rate 0: pos + vel dt, as dead reckoning):

        v(t) = R(w t) v,   p(t) = p + [sin(w t) v + (1 - cos(w t)) J v] / w

    with R the rotation of (north, east) by w t and J v = (-v_e, v_n)."""
    vn, ve, vd = vel
    theta = turn_rate_rps * dt_s
    if abs(theta) < 1e-9:
        return ((pos[0] + vn * dt_s, pos[1] + ve * dt_s, pos[2] + vd * dt_s), vel)
    s, c = math.sin(theta), math.cos(theta)
    half = math.sin(0.5 * theta)
    k1 = s / turn_rate_rps
    k2 = 2.0 * half * half / turn_rate_rps          # (1 - cos) without its cancellation
    return ((pos[0] + vn * k1 - ve * k2, pos[1] + ve * k1 + vn * k2, pos[2] + vd * dt_s),
            (vn * c - ve * s, vn * s + ve * c, vd))


def predicted_speeding(pos, vel, turn_rate_rps, speed_rate_mps2, dt_s):
    """``predicted`` with the speed changing at speed_rate_mps2 along the velocity: the
    coordinated turn flown at the mean speed over dt_s, ending at the speed it reaches.
    Exact in straight flight, pos + v dt + (v/|v|) a dt^2 / 2; a speed slowing to zero
    within dt_s stops there, |v|^2 / (2 |a|) on (the turn's path scaled so). A speed
    rate of 0 is ``predicted`` bit for bit."""
    p, v = predicted(pos, vel, turn_rate_rps, dt_s)
    speed = norm3(vel[0], vel[1], vel[2])
    if speed_rate_mps2 == 0.0 or speed < EPS_M:
        return p, v
    gain = speed_rate_mps2 * dt_s / speed            # the speed's relative change over dt
    if gain >= -1.0:
        k_v, k_p = 1.0 + gain, 1.0 + 0.5 * gain
    else:                                            # stopped after dt / -gain
        k_v, k_p = 0.0, -0.5 / gain
    return ((pos[0] + (p[0] - pos[0]) * k_p, pos[1] + (p[1] - pos[1]) * k_p,
             pos[2] + (p[2] - pos[2]) * k_p), (v[0] * k_v, v[1] * k_v, v[2] * k_v))


def near(a, b, d_n_m):
    """Closer than d_N: a neighbour of (19)."""
    return norm3(a[0] - b[0], a[1] - b[1], a[2] - b[2]) < d_n_m


def hold_reference(pos, vel_held, down_held_m):
    """Hold with no live leader: a virtual leader at our own horizontal position, at the
    altitude we had, moving with the horizontal velocity we had. Velocity alignment (3)
    holds course and speed, distance adjustment (1) with d_e = 0 the altitude, and
    collision avoidance still acts."""
    return (pos[0], pos[1], down_held_m), vel_held


def blend(a, b, w):
    """(1 - w) a + w b: a front-mode follower's command towards its own leader blended with
    the one towards the main leader (GuidanceParams.leader_weight)."""
    return ((1.0 - w) * a[0] + w * b[0], (1.0 - w) * a[1] + w * b[1],
            (1.0 - w) * a[2] + w * b[2])


def finite_or_zero(a):
    """No NaN or Inf ever leaves the controller: a non-finite command becomes zero."""
    if math.isfinite(a[0] + a[1] + a[2]):
        return a
    return 0.0, 0.0, 0.0
