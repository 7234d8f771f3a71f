"""Navigation errors: what a vehicle's EKF reports, given what the plant flies.

Pure numpy, seeded, no clock: ``NavErrors.step(t_s, pos, vel)`` takes the plant's true
NED position and velocity of N vehicles at simulated time t_s and leaves in
``est_pos`` / ``est_vel`` what the autopilot's EKF outputs (GLOBAL_POSITION_INT,
LOCAL_POSITION_NED, VFR_HUD) and in ``raw_*`` the latest GNSS fix (GPS_RAW_INT). The
plant is never touched. The MAVLink host (sitl.host) and the lockstep runner
(swarm.run.lockstep) both step this one object, before the telemetry is built, so both
report identically.

The model, per vehicle and NED axis (docs/sitl.md, "Navigation errors"; the numbers
of each class and their sources: docs/references.md):

- Bias: a first-order Gauss-Markov process of standard deviation sigma and
  correlation time tau, stepped exactly over any dt:
      x <- e^(-dt/tau) x + sigma sqrt(1 - e^(-2 dt/tau)) w,   w ~ N(0, 1).
  A part is common to the swarm: bias_i = sqrt(rho) c + sqrt(1 - rho) e_i, c one
  process shared by every vehicle of the class, e_i each vehicle's own, all of unit
  variance times sigma. Then var(bias_i) = sigma^2 and corr(bias_i, bias_j) = rho,
  so the relative error a formation feels has sigma_rel = sigma sqrt(2 (1 - rho)).
- Raw fixes: at the GNSS rate, on epochs of the run's clock (every receiver on GPS
  time), each the true position at the epoch plus the bias, white noise and any
  injected glitch; it reaches the autopilot ``lag_s`` later (GPS_RAW_INT then
  carries it, its time_usec the epoch's).
- EKF output: the filter fuses each fix at its own (delayed) time and propagates to
  now on the inertial sensors, so its output is current, smooth, and its error is the
  GNSS error low-passed: e <- e + (1 - e^(-dt/tau_ekf)) (e_fix - e), with e_fix the
  last fused fix's error. The inertial propagation is taken as perfect over the
  filter's horizon (seconds), so truth + e is the output.
- Innovation checks, as ArduPilot's EKF3 makes them: a fix whose horizontal
  innovation exceeds ``gate_sigmas`` times its 1-sigma accuracy is rejected (the
  output coasts); one beyond ``glitch_radius_m`` (EK3_GLITCH_RAD, 25 m) resets the
  filter to the GNSS position at once, a step in the output; rejected for
  ``reset_timeout_s`` in a row, the filter also resets to it.
- GNSS off (SIM_GPS1_ENABLE 0): no fixes, GPS_RAW_INT says NO_FIX, the output coasts
  with the last error (no dead-reckoning drift is modelled).

``ideal`` vehicles with no glitch are passed through bit for bit (the arrays' own
values), so a run with the model off reports what it reported before this module.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

GNSS_CLASSES = ("ideal", "rtk", "standard")
GATE_SIGMAS = 5.0              # EK3_POS_I_GATE 500: 5 standard deviations
GLITCH_RADIUS_M = 25.0         # EK3_GLITCH_RAD default
NORMALS_BLOCK = 3 * 512       # unit normals drawn from a vehicle's generator at a time
RESET_TIMEOUT_S = 10.0         # EKF3's GPS retry time when it has airspeed
EKF_TAU_S = 1.0                # the output's time constant on GNSS (a modelling choice)
FIX_NONE, FIX_3D, FIX_RTK_FIXED = 0, 3, 6   # GPS_FIX_TYPE values used


@dataclass(frozen=True)
class GnssClass:
    """One receiver class's numbers (docs/references.md for their sources)."""
    name: str
    bias_h_m: float          # 1-sigma Gauss-Markov bias per horizontal axis
    bias_v_m: float          # ... vertical
    tau_h_s: float           # its correlation time, horizontal
    tau_v_s: float
    noise_h_m: float         # white noise per fix, per horizontal axis
    noise_v_m: float
    vel_noise_mps: float     # white noise per fix, per velocity axis
    rate_hz: float           # fixes a second
    lag_s: float             # fix epoch to its arrival at the autopilot
    common_fraction: float   # rho: the bias's share common to nearby receivers
    fix_type: int
    satellites: int
    hdop: float

    @property
    def h_acc_m(self) -> float:
        """1-sigma horizontal (radial) error of a raw fix, as h_acc reports it."""
        return math.sqrt(2.0 * (self.bias_h_m ** 2 + self.noise_h_m ** 2))

    @property
    def v_acc_m(self) -> float:
        return math.hypot(self.bias_v_m, self.noise_v_m)

    @property
    def vel_acc_mps(self) -> float:
        return math.sqrt(2.0) * self.vel_noise_mps

    @property
    def relative_sigma_m(self) -> float:
        """1-sigma per horizontal axis of the bias difference of two vehicles."""
        return self.bias_h_m * math.sqrt(2.0 * (1.0 - self.common_fraction))


CLASSES: dict[str, GnssClass] = {
    # Today's output: the plant's position, no errors. What GPS_RAW_INT claims stays as
    # it was (3D fix, 12 satellites, HDOP 0.8, VDOP 1.2).
    "ideal": GnssClass("ideal", 0.0, 0.0, 60.0, 60.0, 0.0, 0.0, 0.0, 5.0, 0.0, 0.0,
                       FIX_3D, 12, 0.8),
    # u-blox ZED-F9P class RTK fixed: 0.01 m + 1 ppm CEP, 10 Hz.
    "rtk": GnssClass("rtk", 0.01, 0.015, 60.0, 60.0, 0.005, 0.01, 0.02, 10.0, 0.11, 0.5,
                     FIX_RTK_FIXED, 28, 0.6),
    # u-blox M8/M9 single frequency, no SBAS: 2.5 m CEP (GPS + GLONASS), 0.05 m/s.
    "standard": GnssClass("standard", 2.1, 3.2, 60.0, 60.0, 0.3, 0.5, 0.05, 5.0, 0.11, 0.8,
                          FIX_3D, 14, 0.9),
}


def gnss_class(name: str) -> GnssClass:
    try:
        return CLASSES[name]
    except KeyError:
        raise ValueError(f"gps = {name!r}: expected one of {', '.join(GNSS_CLASSES)}") from None


def gm_step(x: np.ndarray, sigma, tau_s, dt_s: float, w: np.ndarray) -> np.ndarray:
    """Exact first-order Gauss-Markov step of x over dt_s, driven by unit normals w."""
    tau = np.asarray(tau_s, dtype=float)
    gain = np.asarray(sigma, dtype=float) * np.sqrt(-np.expm1(-2.0 * dt_s / tau))
    return np.exp(-dt_s / tau) * x + gain * w


@dataclass
class RawFix:
    """The latest GNSS fix that reached the autopilot (NED, the scenario frame)."""
    time_s: float
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray


class NavErrors:
    """N vehicles' navigation errors; ``classes`` one GnssClass a vehicle."""

    def __init__(self, classes: list[GnssClass], seed: int, sysids: list[int] | None = None,
                 common_fraction: float | None = None):
        """Random draws: the shared processes from (seed, 0), vehicle sysid's own from
        (seed, sysid), so a swarm split over several hosts given one seed still shares
        its common error, and a vehicle's errors do not depend on who else is simulated."""
        n = len(classes)
        self.n = n
        self.seed = int(seed)
        self.sysids = list(range(1, n + 1)) if sysids is None else list(sysids)
        self._rng_common = np.random.default_rng([self.seed, 0])
        self._rngs = [np.random.default_rng([self.seed, s]) for s in self.sysids]
        self._bufs = [(np.empty(0), 0) for _ in self.sysids]
        self.classes = list(classes)
        if common_fraction is not None:
            if not 0.0 <= common_fraction <= 1.0:
                raise ValueError(f"common_fraction = {common_fraction}: expected 0..1")
            self.classes = [replace(c, common_fraction=common_fraction) for c in self.classes]
        self.glitch_ned_m = np.zeros((n, 3))
        self.enabled = np.ones(n, dtype=bool)
        self.stuck = np.zeros(n, dtype=bool)         # repeating one fix (failure injection)
        self._stuck_fix: list[tuple[np.ndarray, np.ndarray] | None] = [None] * n
        self._apply_classes()
        # Each class's shared process, one row per class name, and each vehicle's own,
        # both of unit variance, started stationary (no warm-up).
        self._group = np.array([sorted({c.name for c in self.classes}).index(c.name)
                                for c in self.classes], dtype=int)
        self._common = self._rng_common.standard_normal((self._group.max() + 1 if n else 0, 3))
        self._own = self._normals(1)
        self.t_s: float | None = None
        self.est_pos = np.zeros((n, 3))
        self.est_vel = np.zeros((n, 3))
        self.err_pos = np.zeros((n, 3))      # the EKF output's error now
        self.err_vel = np.zeros((n, 3))
        self._target = np.zeros((n, 3))      # the last fused fix's error
        self._vtarget = np.zeros((n, 3))
        self._next_epoch = np.zeros(n)
        self._queue: list[deque] = [deque() for _ in range(n)]
        self._next_release = math.inf
        self.raw: list[RawFix | None] = [None] * n
        # The same latest fixes as rows, for gnss_rows: time (NaN: none yet), pos, vel.
        self._raw_rows = np.full((n, 7), np.nan)
        self._rejected_since = np.full(n, np.nan)
        self.counters = {"fixes": 0, "rejected": 0, "resets": 0}
        self.resets = np.zeros(n, dtype=int)

    def _apply_classes(self) -> None:
        c = self.classes
        self.sigma = np.array([[k.bias_h_m, k.bias_h_m, k.bias_v_m] for k in c]).reshape(-1, 3)
        self.tau = np.array([[k.tau_h_s, k.tau_h_s, k.tau_v_s] for k in c]).reshape(-1, 3)
        self.noise = np.array([[k.noise_h_m, k.noise_h_m, k.noise_v_m] for k in c]).reshape(-1, 3)
        self.vel_noise = np.array([k.vel_noise_mps for k in c])
        self.rate_hz = np.array([k.rate_hz for k in c])
        self.lag_s = np.array([k.lag_s for k in c])
        self.rho = np.array([k.common_fraction for k in c])
        self._ideal = np.array([k.name == "ideal" for k in c], dtype=bool)
        # What GPS_RAW_INT reports of each class (gnss_rows).
        self._reported = np.array([[k.fix_type, k.satellites, k.hdop, k.h_acc_m, k.v_acc_m,
                                    k.vel_acc_mps] for k in c], float).reshape(-1, 6)
        self._all_ideal = bool(np.all(self._ideal))
        self._none_ideal = not bool(np.any(self._ideal))
        # Handed out by passthrough as they are: read-only, so no caller can change them.
        self._all_true = np.ones(len(c), dtype=bool)
        self._all_false = np.zeros(len(c), dtype=bool)
        self._all_true.setflags(write=False)
        self._all_false.setflags(write=False)
        self._steps: dict = {}          # dt -> the step's constant factors
        self._touched = getattr(self, "_touched", False)

    # -- run-time changes (PARAM_SET) ---------------------------------------------------
    def set_class_value(self, i: int, **values) -> None:
        """Vehicle i's class with some numbers changed (SIM_GPS1_NOISE, _HZ, _LAG_MS)."""
        self.classes[i] = replace(self.classes[i], **values)
        self._apply_classes()

    @property
    def passthrough(self) -> np.ndarray:
        """Vehicles whose output is the plant's, bit for bit."""
        if self._all_ideal and not self._touched:
            return self._all_true       # the common case, checked every physics step
        self._touched = True            # errors may be under way: later, check them
        if self._none_ideal:            # the field's common case: only an ideal class
            return self._all_false      # passes through, whatever the errors are
        return self._ideal & self.enabled & ~self.stuck & \
            ~np.any(self.glitch_ned_m != 0.0, axis=1) & \
            ~np.any(self.err_pos != 0.0, axis=1) & ~np.any(self.err_vel != 0.0, axis=1)

    @property
    def all_passthrough(self) -> bool:
        """Every vehicle's output is the plant's (passthrough.all(), without building it
        in the common case)."""
        if self._all_ideal and not self._touched:
            return True
        if self._none_ideal:
            return len(self._ideal) == 0
        return bool(self.passthrough.all())

    def set_glitch(self, i: int, ned_m) -> None:
        """Vehicle i's fixes offset by ``ned_m`` from now on (SIM_GPS1_GLTCH_*)."""
        self.glitch_ned_m[i] = ned_m
        self._touched = True

    def set_enabled(self, i: int, on: bool) -> None:
        """Vehicle i's receiver on or off (SIM_GPS1_ENABLE)."""
        self.enabled[i] = on
        self._touched = True

    def set_stuck(self, i: int, on: bool, pos_ned_m, vel_ned_mps) -> None:
        """Vehicle i's receiver repeats its latest fix, freshly stamped, from now on
        (PX4's GPS ``stuck`` failure): the modelled receiver's, or where none has been
        made (a vehicle reporting the plant's own state), ``pos_ned_m``/``vel_ned_mps``,
        the state it reports now."""
        raw = self.raw[i]
        self.stuck[i] = on
        if not on:
            self._stuck_fix[i] = None
        elif raw is not None:
            self._stuck_fix[i] = (raw.pos_ned_m.copy(), raw.vel_ned_mps.copy())
        else:
            self._stuck_fix[i] = (np.array(pos_ned_m, float), np.array(vel_ned_mps, float))
        self._touched = True

    def bias(self) -> np.ndarray:
        """(N, 3) bias now, m."""
        rho = self.rho[:, None]
        unit = np.sqrt(rho) * self._common[self._group] + np.sqrt(1.0 - rho) * self._own
        return self.sigma * unit

    # -- stepping -------------------------------------------------------------------------
    def step(self, t_s: float, pos: np.ndarray, vel: np.ndarray) -> None:
        pos = np.asarray(pos, dtype=float).reshape(self.n, 3)
        vel = np.asarray(vel, dtype=float).reshape(self.n, 3)
        if self.t_s is None:
            self.t_s = t_s
            self._next_epoch[:] = t_s
            self._next_epoch_min = t_s
        dt = t_s - self.t_s
        if dt > 0.0:
            f = self._steps.get(dt)
            if f is None:
                tau_c = self._group_tau()
                f = self._steps[dt] = (np.exp(-dt / tau_c), np.sqrt(-np.expm1(-2.0 * dt / tau_c)),
                                       np.exp(-dt / self.tau), np.sqrt(-np.expm1(-2.0 * dt / self.tau)),
                                       -math.expm1(-dt / EKF_TAU_S))
            phi_c, g_c, phi_o, g_o, a = f
            # gm_step, with the factors of this dt computed once.
            self._common = phi_c * self._common + g_c * self._rng_common.standard_normal(
                self._common.shape)
            self._own = phi_o * self._own + g_o * self._normals(1)
            self.err_pos += a * (self._target - self.err_pos)
            self.err_vel += a * (self._vtarget - self.err_vel)
        self.t_s = t_s
        self._fixes(t_s, pos, vel)
        through = self.passthrough
        if not through.any():
            self.est_pos, self.est_vel = pos + self.err_pos, vel + self.err_vel
        else:
            self.est_pos = np.where(through[:, None], pos, pos + self.err_pos)
            self.est_vel = np.where(through[:, None], vel, vel + self.err_vel)

    def _normals(self, k: int, rows=None) -> np.ndarray:
        """(len(rows), 3 k) unit normals, each vehicle's the next of its own generator's
        stream (drawn NORMALS_BLOCK at a time: the same numbers, fewer calls)."""
        rows = range(self.n) if rows is None else rows
        out = np.empty((len(rows), 3 * k))
        for r, i in enumerate(rows):
            buf, at = self._bufs[i]
            if at + 3 * k > len(buf):
                buf, at = np.concatenate([buf[at:], self._rngs[i].standard_normal(NORMALS_BLOCK)]), 0
            out[r] = buf[at:at + 3 * k]
            self._bufs[i] = (buf, at + 3 * k)
        return out

    def _group_tau(self) -> np.ndarray:
        tau = np.zeros((self._common.shape[0], 3))
        for i, g in enumerate(self._group):
            tau[g] = self.tau[i]
        return tau

    def _fixes(self, t_s: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """Make the fixes due at this epoch, deliver the ones whose lag has passed."""
        if t_s + 1e-9 >= self._next_epoch_min:
            due = np.flatnonzero(t_s + 1e-9 >= self._next_epoch)
        else:
            due = np.zeros(0, dtype=np.intp)
        if len(due):
            bias = self.bias()
            draws = self._normals(2, due.tolist())
            w, wv = draws[:, :3], draws[:, 3:]
            for k, i in enumerate(due.tolist()):
                period = 1.0 / self.rate_hz[i]
                # The next epoch on the run's grid of this rate.
                self._next_epoch[i] = (math.floor(t_s / period + 1e-6) + 1) * period
                self._next_epoch_min = float(self._next_epoch.min())
                if not self.enabled[i]:
                    continue
                if self.stuck[i]:
                    snap = self._stuck_fix[i]
                    if snap is None:
                        continue
                    fix_p, fix_v = snap
                    err, verr = fix_p - pos[i], fix_v - vel[i]
                else:
                    err = bias[i] + self.noise[i] * w[k] + self.glitch_ned_m[i]
                    verr = self.vel_noise[i] * wv[k]
                    fix_p, fix_v = pos[i] + err, vel[i] + verr
                self._queue[i].append((t_s + self.lag_s[i], t_s, fix_p, fix_v, err, verr))
                self._next_release = min(self._next_release, t_s + self.lag_s[i])
        if t_s + 1e-9 < self._next_release:
            return
        self._next_release = math.inf
        for i, q in enumerate(self._queue):
            while q and q[0][0] <= t_s + 1e-9:
                _, t_fix, p, v, err, verr = q.popleft()
                self.raw[i] = RawFix(t_fix, p, v)
                self._raw_rows[i, 0], self._raw_rows[i, 1:4], self._raw_rows[i, 4:] = t_fix, p, v
                self._fuse(i, t_s, err, verr)
            if q:
                self._next_release = min(self._next_release, q[0][0])

    def _fuse(self, i: int, t_s: float, err: np.ndarray, verr: np.ndarray) -> None:
        self.counters["fixes"] += 1
        innov = math.hypot(err[0] - self.err_pos[i, 0], err[1] - self.err_pos[i, 1])
        gate = GATE_SIGMAS * max(self.classes[i].h_acc_m, 0.5)
        since = self._rejected_since[i]
        if innov > GLITCH_RADIUS_M or (innov > gate and not math.isnan(since)
                                        and t_s - since >= RESET_TIMEOUT_S):
            # Reset to the GNSS position: the output steps there at once.
            self.err_pos[i] = err
            self._target[i] = err
            self._vtarget[i] = verr
            self._rejected_since[i] = np.nan
            self.counters["resets"] += 1
            self.resets[i] += 1
        elif innov > gate:
            self.counters["rejected"] += 1
            if math.isnan(since):
                self._rejected_since[i] = t_s
        else:
            self._target[i] = err
            self._vtarget[i] = verr
            self._rejected_since[i] = np.nan

    def gnss_rows(self, now_s: float) -> np.ndarray:
        """Every receiver's latest fix as GPS_RAW_INT reports it, one row a vehicle
        (sitl.telemetry_rows.GNSS_COLUMNS: fix type, its age at ``now_s``, position,
        velocity, satellites, HDOP, accuracies); all zeros with the receiver off or
        before its first fix; NaN where the vehicle reports the plant's own state."""
        raw, k = self._raw_rows, self._reported
        out = np.zeros((self.n, 13))
        fix = self.enabled & ~np.isnan(raw[:, 0])
        out[fix, 0] = k[fix, 0]
        out[fix, 1] = now_s - raw[fix, 0]
        out[fix, 2:8] = raw[fix, 1:]
        out[fix, 8:] = k[fix, 1:]
        out[self.passthrough] = np.nan
        return out

    def fix_type(self, i: int) -> int:
        if not self.enabled[i] or self.raw[i] is None:
            return FIX_NONE
        return self.classes[i].fix_type
