"""A distributed run's pace: did its simulated clock keep the speed-up asked for, and what to ask instead."""
from __future__ import annotations

from dataclasses import dataclass

# A run whose simulated clock advanced at less than this share of the speed asked for
# fails: its "x4" (or "real time") was not true, and timings measured in it (latencies,
# timeouts judged on the wall) mean nothing (issue: the launcher must say so).
PACE_MIN_FRACTION = 0.9
PACE_MIN_WALL_S = 1.0      # shorter windows are all start-up noise: not judged
# A run whose SITL ran this far behind its own schedule on average fails too, even if
# it caught up by the end: a tenth of a second is five guidance periods, and half of
# the companion's SETPOINT_LIVE_S, so the companions' wall-clock checks were judged
# against vehicles that late.
PACE_MAX_LAG_S = 0.1
# What a run that fell behind suggests in its last line: the largest of these below the
# one asked that it kept with a fifth to spare (a busy machine's pace varies from run to
# run by about that: docs/performance.md).
SPEEDUP_STEPS = (8.0, 4.0, 3.0, 2.0, 1.5, 1.0)
ADVICE_MARGIN = 0.8


@dataclass(frozen=True)
class Pace:
    """How fast the simulated clock ran against the wall, seen on the bus: the newest
    state time over the launcher's wall clock, from the first state to the last; and the
    SITL's own account (sitl.host.PacingStats, from its sitl_pacing.json), if it wrote one:
    its real-time factor, missed deadlines and lag. The run fails when either real-time
    factor is below PACE_MIN_FRACTION of the one asked, or the SITL's mean lag is above
    PACE_MAX_LAG_S."""
    requested: float
    sim_s: float
    wall_s: float
    sitl: dict | None = None

    @property
    def achieved(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def sitl_achieved(self) -> float | None:
        if self.sitl is None or self.sitl["wall_s"] < PACE_MIN_WALL_S:
            return None
        return self.sitl["sim_s"] / self.sitl["wall_s"]

    @property
    def sitl_lag_s(self) -> float | None:
        """The SITL's mean lag behind its schedule, if it ran long enough to judge."""
        if self.sitl is None or self.sitl_achieved is None:
            return None
        return float(self.sitl["lag_mean_s"])

    @property
    def too_slow(self) -> bool:
        low = PACE_MIN_FRACTION * self.requested
        bus = self.wall_s >= PACE_MIN_WALL_S and self.achieved < low
        sitl = self.sitl_achieved
        return bus or (sitl is not None and sitl < low)

    @property
    def too_late(self) -> bool:
        lag = self.sitl_lag_s
        return lag is not None and lag > PACE_MAX_LAG_S

    @property
    def fell_behind(self) -> bool:
        return self.too_slow or self.too_late

    def line(self) -> str:
        out = (f"real-time factor x{self.achieved:.2f} achieved of x{self.requested:g} asked "
               f"({100 * self.achieved / self.requested:.0f} %; {self.sim_s:.1f} s simulated "
               f"in {self.wall_s:.1f} s, from the first bus state to the last)")
        if self.sitl is not None:
            s = self.sitl
            out += (f"; SITL x{self.sitl_achieved or 0.0:.2f} by its own clock, missed deadlines "
                    f"{100 * s['miss_rate']:.1f} %, mean lag {1e3 * s['lag_mean_s']:.1f} ms, "
                    f"max {1e3 * s['lag_max_s']:.0f} ms")
        return out

    def failure(self) -> str | None:
        if not self.fell_behind:
            return None
        advice = "the machine could not keep up (fewer vehicles, a lower --speedup, or --lockstep)"
        if not self.too_slow:
            return (f"the SITL ran a mean {1e3 * (self.sitl_lag_s or 0.0):.0f} ms behind its "
                    f"schedule, above the {1e3 * PACE_MAX_LAG_S:.0f} ms bound: {advice}")
        sitl = self.sitl_achieved
        ran = min(self.achieved, sitl) if sitl is not None else self.achieved
        return (f"the simulation ran at x{ran:.2f}, below {100 * PACE_MIN_FRACTION:.0f} % "
                f"of the x{self.requested:g} asked: {advice}")

    def advice(self) -> str | None:
        """What to do, said as the command's last line when the run fell behind: a
        --speedup it would have kept, or what to change when even x1 was too much."""
        if not self.fell_behind:
            return None
        sitl = self.sitl_achieved
        kept = min(self.achieved, sitl) if sitl is not None else self.achieved
        # Late but not slow: it kept the pace on average by running behind; half of it.
        target = ADVICE_MARGIN * kept if self.too_slow else self.requested / 2
        lower = [s for s in SPEEDUP_STEPS if s < self.requested and s <= target]
        if not lower and self.requested > 1.0 and kept >= PACE_MIN_FRACTION:
            lower = [1.0]
        if lower:
            return (f"this machine could not keep x{self.requested:g} (it kept "
                    f"x{kept:.2f}): run it again with --speedup {lower[0]:g}, or with "
                    "--lockstep (one process, no clock to keep)")
        return (f"this machine could not keep x{self.requested:g} (it kept x{kept:.2f}): "
                "run it when other work here is done, fly fewer vehicles here or spread "
                "them over hosts (docs/several-hosts.md), or run with --lockstep (one "
                "process, no clock to keep)")

    def as_dict(self) -> dict:
        return {"requested": self.requested, "achieved": self.achieved, "sim_s": self.sim_s,
                "wall_s": self.wall_s, "min_fraction": PACE_MIN_FRACTION,
                "max_lag_s": PACE_MAX_LAG_S,
                "fell_behind": self.fell_behind, "sitl": self.sitl}
