"""The process side of formation-sitl: one loop steps the Fleet at the physics rate,
paced against wall time x speedup, and serves every vehicle's sockets in between.

Pacing: simulated time t corresponds to wall time t0 + t / speedup. The loop steps from
t_k to t_k+1 once the wall clock reaches the wall time of t_k+1, so the simulation never
runs ahead of the wall and, when the machine keeps up, trails it by less than one step.
While it waits it sleeps in select() on all sockets, so a datagram is handled when it
arrives, not a tick later. A tick that starts more than one physics period late is a
missed deadline: counted, then caught up by running the next ticks back to back. A lag
beyond ``max_lag_s`` (a suspended laptop, a debugger) re-anchors the clock instead of
replaying seconds at full speed; that is counted too.

Between steps, every socket is polled (non-blocking) at least once per tick, even when
behind, so a late host still answers commands.

A start instant (``run(start_at_utc_s=...)``, formation-sitl --start-at) anchors t = 0 to
a UTC wall-clock instant instead of "now": hosts whose clocks agree (NTP, or one kernel)
and which are given the same instant and speedup then step the same simulated time at
the same wall time, so vehicles simulated on different hosts fly one swarm. The instant
is turned into this clock's reading once, so the pacing stays on the monotonic clock.
A host not ready by then refuses to start (``StartMissed``). Once started, such a host
never re-anchors its clock: the others did not wait, so after a stall it catches up
(ticks back to back) to be in step with them again, however long the lag.
"""
from __future__ import annotations

import gc
import math
import selectors
import threading
import time
from dataclasses import dataclass

from messages.lifecycle import StopEvent
from sitl.endpoint import MAX_DATAGRAM, Endpoint
from sitl.telemetry import Telemetry

TLOG_FLUSH_TICKS = 10         # 50 ms of simulated time at 200 Hz
WATCHDOG_PERIOD_S = 0.5       # how often ``watchdog`` (the parent-death check) runs


@dataclass
class PacingStats:
    ticks: int = 0
    missed: int = 0           # ticks that started more than one period late
    resets: int = 0           # clock re-anchored after a lag beyond max_lag_s
    lag_sum_s: float = 0.0    # wall-clock lateness of tick starts, summed
    lag_max_s: float = 0.0
    busy_s: float = 0.0       # wall time spent outside select() waits

    @property
    def miss_rate(self) -> float:
        return self.missed / self.ticks if self.ticks else 0.0

    @property
    def lag_mean_s(self) -> float:
        return self.lag_sum_s / self.ticks if self.ticks else 0.0

    def as_dict(self, sim_s: float, wall_s: float) -> dict:
        """The figures of ``summary``, for a launcher to judge the run by."""
        return {"ticks": self.ticks, "sim_s": sim_s, "wall_s": wall_s, "missed": self.missed,
                "miss_rate": self.miss_rate, "lag_mean_s": self.lag_mean_s,
                "lag_max_s": self.lag_max_s, "resets": self.resets,
                "load": self.busy_s / max(wall_s, 1e-9)}

    def summary(self, sim_s: float, wall_s: float) -> str:
        return (f"{self.ticks} ticks, sim {sim_s:.2f} s in wall {wall_s:.2f} s, "
                f"missed deadlines {self.missed} ({100 * self.miss_rate:.2f} %), "
                f"mean lag {1e3 * self.lag_mean_s:.2f} ms, max lag {1e3 * self.lag_max_s:.1f} ms, "
                f"clock resets {self.resets}, load {100 * self.busy_s / max(wall_s, 1e-9):.0f} %")


class StartMissed(RuntimeError):
    """The start instant passed before the host was ready to step."""


class Host:
    """Steps ``fleet`` with ``cmd`` and serves ``endpoints`` until ``stop`` is set."""

    def __init__(self, fleet, cmd, endpoints: list[Endpoint], speedup: float = 1.0,
                 stop: threading.Event | StopEvent | None = None, max_lag_s: float = 1.0,
                 watchdog=None, clock=time.monotonic, field=None):
        if not speedup > 0:
            raise ValueError(f"speedup {speedup}: expected > 0")
        self.fleet, self.cmd, self.endpoints = fleet, cmd, endpoints
        self.speedup = float(speedup)
        self.stop = stop or threading.Event()
        self.max_lag_s = max_lag_s
        self.watchdog = watchdog          # callable returning True to stop the host
        self.clock = clock
        self.field = field              # sitl.field: navigation errors and wind, or None
        for ep in endpoints:            # setpoint loss judged on our wall clock too
            ep.control.watch_wall_clock(clock, self.speedup)
        self.stats = PacingStats()
        self.wall_s = 0.0
        self.epoch_us = endpoints[0].epoch_us if endpoints else int(time.time() * 1e6)
        # select() waits to the microsecond; epoll rounds a timeout up to a whole
        # millisecond, which at 5x and more is longer than a tick. epoll only past
        # select()'s 1024-descriptor limit.
        n_socks = sum(len(ep.links) for ep in endpoints)
        self._sel = (selectors.SelectSelector() if n_socks < 900
                     else selectors.DefaultSelector())
        for ep in endpoints:
            for link in ep.links:
                self._sel.register(link.sock, selectors.EVENT_READ, (ep, link))
        self._buf = bytearray(MAX_DATAGRAM + 1)    # +1 tells an oversized datagram apart
        self.telemetry = Telemetry(fleet, cmd, endpoints, self.epoch_us, field)
        # Endpoints with news after the next step (sitl.endpoint: changed, params_pending).
        self._attention: set = set(endpoints)
        self._params_pending: set = set()
        for ep in endpoints:
            ep.attention, ep.params_pending = self._attention, self._params_pending
        self.ready = threading.Event()             # set once sockets are serving

    def _snapshot(self) -> None:
        if self.field is not None:
            self.field.after_step(self.fleet)
        if self._attention:
            for ep in self._attention:
                ep.announce()
            self._attention.clear()
        self.telemetry.send()
        if self._params_pending:
            for ep in list(self._params_pending):
                if not ep.after_streams():
                    self._params_pending.discard(ep)

    def _poll(self, timeout_s: float) -> None:
        for key, _ in self._sel.select(timeout_s):
            ep, link = key.data
            ep.poll(link, self._buf)

    def run(self, duration_s: float | None = None,
            start_at_utc_s: float | None = None) -> PacingStats:
        """Run until ``stop`` is set, the watchdog fires, or ``duration_s`` of simulated
        time has passed; from ``start_at_utc_s`` (UTC, s) if given, else from now."""
        dt = self.fleet.dt_s
        period = dt / self.speedup
        st = self.stats
        anchor = None if start_at_utc_s is None else self._wait_for(start_at_utc_s)
        if self.stop.is_set():
            return st
        self._snapshot()                  # first streams go out at t = 0
        # Everything built so far (numba, numpy, pymavlink, the fleet) lives as long as
        # the run: move it out of the collector's sight. Otherwise each full collection
        # walks it all, a 20-50 ms pause that misses deadlines in bursts.
        gc.collect()
        gc.freeze()
        self.ready.set()
        t_start = self.clock() if anchor is None else anchor
        t0 = t_start - self.fleet.time_s / self.speedup
        k = round(self.fleet.time_s / dt)
        next_watchdog = t_start + WATCHDOG_PERIOD_S
        max_lag_s = self.max_lag_s if anchor is None else math.inf   # in step with others
        busy_from = t_start
        try:
            while not self.stop.is_set():
                if duration_s is not None and self.fleet.time_s >= duration_s - 1e-9:
                    break
                deadline = t0 + (k + 1) * period
                now = self.clock()
                st.busy_s += now - busy_from
                self._poll(0.0)           # at least once a tick, even when late
                now = self.clock()
                while now < deadline:
                    self._poll(deadline - now)
                    now = self.clock()
                busy_from = now
                lag = now - deadline
                st.ticks += 1
                st.lag_sum_s += lag
                st.lag_max_s = max(st.lag_max_s, lag)
                if lag > period:
                    st.missed += 1
                    if lag > max_lag_s:
                        st.resets += 1
                        t0 += lag
                if now >= next_watchdog:
                    next_watchdog = now + WATCHDOG_PERIOD_S
                    if self.watchdog is not None and self.watchdog():
                        break
                for ep in self.endpoints:
                    ep.before_step()
                if self.field is not None:
                    self.field.before_step(self.fleet, dt)
                self.fleet.step(self.cmd, dt)
                k += 1
                self._snapshot()
                if k % TLOG_FLUSH_TICKS == 0:
                    self.flush_logs()
        finally:
            self.wall_s = self.clock() - t_start
            self.flush_logs()
        return st

    def _wait_for(self, start_utc_s: float, wall=time.time) -> float:
        """Sleep (stop still heard) until the wall clock reads ``start_utc_s``; that
        instant on ``self.clock``."""
        anchor = self.clock() + (start_utc_s - wall())
        late = self.clock() - anchor
        if late > self.fleet.dt_s:
            raise StartMissed(f"the start instant {start_utc_s:.3f} passed {late:.2f} s "
                              "before the simulation was ready: give an instant further ahead")
        while not self.stop.is_set() and (left := anchor - self.clock()) > 0:
            self.stop.wait(min(left, WATCHDOG_PERIOD_S))
            if self.watchdog is not None and self.watchdog():
                self.stop.set()           # the parent died while we waited
        return anchor

    def flush_logs(self) -> None:
        for ep in self.endpoints:
            if ep.tlog is not None:
                ep.tlog.flush()

    def close(self) -> None:
        self._sel.close()
        for ep in self.endpoints:
            ep.close()
