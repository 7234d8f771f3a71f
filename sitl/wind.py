"""The air the plant flies in: a steady wind plus Dryden turbulence, per vehicle.

Pure and seeded: ``Wind.update(fleet, dt_s)`` writes ``fleet.wind_ned_mps`` for the next
step from the fleet's present state; the MAVLink host (sitl.host) and the lockstep runner
(swarm.run.lockstep) both call it before each step, so the two run modes fly the same air.
Steady wind as ArduPilot's SITL gives it (SIM_WIND_SPD, SIM_WIND_DIR: the direction the
wind blows FROM, degrees from north), per vehicle so a PARAM_SET changes one vehicle's
air; turbulence (sitl.turbulence, MIL-F-8785C low altitude) at a level per vehicle,
"none", "light", "moderate" or "severe" (SIM_WIND_TURB 0..3 here: ArduPilot's is a gust
amplitude in m/s, this SITL's field is the Dryden spec's, by its W20 level).
"""
from __future__ import annotations

import math

import numpy as np

from sitl.turbulence import W20_KT, DrydenParams, DrydenTurbulence, mil_f_8785c_low_altitude, to_ned

TURBULENCE = ("none",) + tuple(W20_KT)     # SIM_WIND_TURB 0, 1, 2, 3
# The gusts are stepped at most this often (held between): their filters' bandwidth is
# Va / L, under 0.2 rad/s at 100 m, and their discretisation is exact at any step, so
# 50 Hz is the same field as 200 Hz at a quarter of the cost (0.5 ms a step for five
# vehicles at 200 Hz was 15 times the plant's own step). The lockstep steps at 50 Hz.
TURBULENCE_DT_S = 0.02


def steady_ned(speed_mps: float, from_deg: float) -> tuple[float, float, float]:
    """The NED wind vector of a wind of ``speed_mps`` blowing from ``from_deg``."""
    a = math.radians(from_deg)
    return (-speed_mps * math.cos(a), -speed_mps * math.sin(a), 0.0)


class Wind:
    """n vehicles' air: ``steady`` (n, 3) NED m/s and a turbulence level each."""

    def __init__(self, steady_ned_mps, levels, n: int, rng: np.random.Generator):
        self.n = n
        self.steady = np.array(np.broadcast_to(np.asarray(steady_ned_mps, dtype=float), (n, 3)))
        self.levels = list(levels) if not isinstance(levels, str) else [levels] * n
        for lv in self.levels:
            if lv not in TURBULENCE:
                raise ValueError(f"turbulence = {lv!r}: expected one of {', '.join(TURBULENCE)}")
        self.rng = rng
        self._gust = np.zeros((n, 3))
        self._since_s = 0.0
        self.turb: DrydenTurbulence | None = None
        if any(lv != "none" for lv in self.levels):
            self._start_turbulence()

    def _start_turbulence(self) -> None:
        first = next(lv for lv in self.levels if lv != "none")
        # A single level: the generator's own per-step update (bit for bit what the
        # lockstep's wind fault flew before this module); mixed levels: ours (update).
        self.turb = DrydenTurbulence(first, self.n, self.rng)

    def set_steady(self, i: int, speed_mps: float, from_deg: float) -> None:
        self.steady[i] = steady_ned(speed_mps, from_deg)

    def set_level(self, i: int, level: str) -> None:
        if level not in TURBULENCE:
            raise ValueError(f"turbulence {level!r}: expected one of {', '.join(TURBULENCE)}")
        self.levels[i] = level
        if self.turb is None and level != "none":
            self._start_turbulence()

    @property
    def still(self) -> bool:
        return self.turb is None and not self.steady.any()    # every physics step: no np.any wrapper

    def _params(self, agl: np.ndarray) -> DrydenParams:
        fields = {k: np.zeros(self.n) for k in DrydenParams.__dataclass_fields__}
        for lv in set(self.levels) - {"none"}:
            sel = np.array([x == lv for x in self.levels])
            p = mil_f_8785c_low_altitude(agl[sel], lv)
            for k in fields:
                fields[k][sel] = getattr(p, k)
        for k in ("l_u_m", "l_v_m", "l_w_m"):      # no turbulence: any finite length
            fields[k][fields[k] == 0.0] = 1.0
        return DrydenParams(**fields)

    def update(self, fleet, dt_s: float) -> None:
        """fleet.wind_ned_mps for the next step, from the fleet's present state."""
        wind = self.steady.copy()
        if self.turb is not None and any(lv != "none" for lv in self.levels):
            self._since_s += dt_s
            if self._since_s >= TURBULENCE_DT_S - 1e-9:
                step, self._since_s = self._since_s, 0.0
                self._gust = self._step_gust(fleet, step)
            wind += self._gust
        fleet.wind_ned_mps[:] = wind

    def _step_gust(self, fleet, dt_s: float) -> np.ndarray:
        """The gust now, NED, and the filters advanced by dt_s."""
        assert self.turb is not None
        air = fleet.vel_ned_mps - fleet.wind_ned_mps
        course = np.arctan2(air[:, 1], air[:, 0])
        agl = -fleet.pos_ned_m[:, 2]          # homes are on the ground at the origin
        if len(set(self.levels)) == 1:
            self.turb.severity = self.levels[0]
            gust = self.turb.step(fleet.airspeed_mps, dt_s, agl)
        else:
            self.turb.severity = None
            self.turb.params = self._params(agl)
            on = np.array([lv != "none" for lv in self.levels], dtype=float)
            gust = self.turb.step(fleet.airspeed_mps, dt_s) * on[:, None]
        return to_ned(gust, course)
