"""A distributed run's timed faults, applied by the launcher as the simulated clock passes them
(signals to companions, link cuts at the relays, ground-station commands and parameters)."""
from __future__ import annotations

import signal
import subprocess

from swarm.run.gcs_link import GcsLink, glitch_params
from swarm.run.mission_client import (
    RTL,
)
from swarm.run.relay import UdpRelay
from swarm.scenario.faults import GpsGlitch, KillCompanion, LeaderRtl, LinkCut, LoseVehicle
from swarm.scenario.file import Scenario


class Injector:
    """Applies the timed faults of a distributed run as the simulated clock passes them."""

    def __init__(self, scenario: Scenario, companions: dict[int, subprocess.Popen],
                 relays: dict[int, UdpRelay], show=None, ground=None):
        """``ground``: the run's ground station (swarm.run.ground_station), for leader_rtl."""
        plan = scenario.fault_plan
        self.companions, self.relays, self.show, self.ground = companions, relays, show, ground
        ours = [f for f in plan.of(KillCompanion, LoseVehicle, LinkCut) if f.sysid in companions]
        if ground is not None:
            ours += plan.of(LeaderRtl)
        self.pending = sorted(ours, key=lambda f: f.at_s)
        self.cuts = [c for c in plan.of(LinkCut) if c.sysid in companions]
        # gps_glitch: PARAM_SETs over the SITL's GCS link (swarm.run.gcs_link), on and off.
        self.glitches = [(f, "on") for f in plan.of(GpsGlitch) if f.sysid in companions]
        self.glitches_all = list(self.glitches)
        self.gcs: GcsLink | None = None
        self.lat_deg = scenario.sitl.origin.lat_deg
        self.departed: set[int] = set()
        self.stopped: set[int] = set()
        self.applied: list = []
        self.cut_started: dict[int, float] = {}

    def silent(self, t_s: float) -> set[int]:
        """Vehicles whose bus state is expected to stop: departed, or cut now."""
        # A glitched vehicle's companion refuses its fix and stops publishing for a while.
        return self.departed | {c.sysid for c in self.cuts if c.at_s <= t_s} | \
            {f.sysid for f, _ in self.glitches_all if f.at_s <= t_s}

    def apply(self, t_s: float) -> None:
        while self.pending and self.pending[0].at_s <= t_s:
            f = self.pending.pop(0)
            if isinstance(f, LeaderRtl):
                self._record(t_s, f"{f.kind}: {self.ground.set_mode(RTL)}")
                continue
            if isinstance(f, LinkCut):
                self.relays[f.sysid].cut.set()
                self.cut_started[f.sysid] = t_s
            else:
                p = self.companions[f.sysid]
                p.send_signal(signal.SIGKILL if isinstance(f, KillCompanion) else signal.SIGSTOP)
                self.departed.add(f.sysid)
                if isinstance(f, LoseVehicle):
                    self.stopped.add(f.sysid)
            self._record(t_s, f"{f.kind} {f.sysid}")
        self._glitches(t_s)
        for c in self.cuts:
            relay = self.relays[c.sysid]
            # The cut lasts its duration from when it really began: the launcher reads
            # the clock off the bus and may start it a little late.
            if relay.cut.is_set() and t_s >= self.cut_started[c.sysid] + c.duration_s:
                relay.cut.clear()
                self._record(t_s, f"link_cut {c.sysid} ends")

    def _glitches(self, t_s: float) -> None:
        if self.gcs is None:
            return
        self.gcs.poll()
        left = []
        for f, step in self.glitches:
            due = f.at_s if step == "on" else f.at_s + f.duration_s
            if t_s < due:
                left.append((f, step))
                continue
            offset = f.offset_ned_m if step == "on" else (0.0, 0.0, 0.0)
            sent = [self.gcs.param_set(f.sysid, k, v)
                    for k, v in glitch_params(offset, self.lat_deg).items()]
            if not all(sent):            # not heard on the GCS port yet: next poll
                left.append((f, step))
                continue
            self._record(t_s, f"gps_glitch {f.sysid} {step}")
            if step == "on":
                left.append((f, "off"))
        self.glitches = left

    def _record(self, t_s: float, what: str) -> None:
        self.applied.append([round(t_s, 3), what])
        if self.show:
            self.show(f"t={t_s:5.1f}s  fault: {what}")

    def journal(self) -> dict:
        return {"mode": "distributed", "applied": self.applied,
                "relays": {str(s): dict(r.counters) for s, r in self.relays.items()}}
