"""In-process companions for tests: the real Node, AutopilotLink and BusNode (real UDP
and real Zenoh sessions), driven by a FakeAutopilot and stepped by the test itself, so a
test decides exactly which states each companion has when its guidance runs. A scenario
with [security] makes them signed (link, bus and the fake autopilot)."""
from __future__ import annotations

import numpy as np
import pytest
from companion_support import PAPER_VEHICLES, free_port, wait_for

from companion.bus_node import BusNode, ZenohOptions, zenoh_config
from companion.link import AutopilotLink, MavlinkUrl
from companion.node import node_class
from companion.scenario import load_companion_scenario
from formation_testing.fake_autopilot import FakeAutopilot
from messages.signing import BusSigner, setup_signing


class InProc:
    def __init__(self, scenario_path, sysid: int, listen: int, connect: list[int],
                 firmware: str = "px4", output: bool = False):
        """``output``: the scenario's output setting for this vehicle (companion.attitude);
        False: acceleration, as the tests written before output adapters expect."""
        self.scenario = load_companion_scenario(scenario_path)
        s = self.scenario.settings
        self.sysid = sysid
        self.key = self.scenario.signing_key()
        self.link = AutopilotLink(MavlinkUrl("udpin", "127.0.0.1", 0), sysid, s.link_timeout_s,
                                  self.scenario.origin, signing_key=self.key)
        self.bus = BusNode(zenoh_config(ZenohOptions(listen=[f"tcp/127.0.0.1:{listen}"],
                                                     connect=[f"tcp/127.0.0.1:{p}" for p in connect],
                                                     multicast=False), s.liveliness_lease_s),
                           self.scenario.swarm_id, sysid,
                           BusSigner(self.key) if self.key is not None else None)
        # The loop the CLI would run: AutopilotLeaderNode for a leader its autopilot flies.
        loop = node_class(self.scenario, sysid)
        self.node = loop(self.link, self.bus, self.scenario.controller(sysid), s,
                         self.scenario.swarm_id,
                         output=self.scenario.output_for(sysid) if output else None)
        self.fake = FakeAutopilot(sysid, self.link.sock.getsockname(), firmware)
        if self.key is not None:
            setup_signing(self.fake.mav, self.key, link_id=0)
        _, _, pos, speed = PAPER_VEHICLES[sysid]
        self.pos0, self.vel = np.array(pos, float), np.array([speed, 0.0, 0.0])
        self.bus_open = True

    def step(self) -> None:
        self.node.step(0.002)
        self.fake.poll()

    def pos(self, t_s: float) -> np.ndarray:
        return self.pos0 + self.vel * t_s

    def fly(self, t_s: float, timeout_s: float = 3.0):
        """One own-state update at vehicle time t_s; returns the setpoint it caused."""
        n = len(self.fake.setpoints)
        self.fake.heartbeat()
        self.fake.fix(t_s, self.pos(t_s), self.vel)
        wait_for(lambda: len(self.fake.setpoints) > n, timeout_s,
                 f"setpoint from companion {self.sysid}", self.step)
        return self.fake.setpoints[-1][1]

    def close_bus(self) -> None:
        if self.bus_open:
            self.bus_open = False
            self.bus.close()

    def close(self) -> None:
        self.close_bus()
        self.link.close()
        self.fake.close()


@pytest.fixture
def companions():
    """make(scenario_path, sysids) -> {sysid: InProc}, a full mesh on loopback TCP."""
    made: list[InProc] = []

    def make(path, sysids, **kwargs):
        ports = {k: free_port() for k in sysids}
        out = {}
        for i, k in enumerate(sysids):
            c = InProc(path, k, ports[k], [ports[j] for j in sysids[:i]], **kwargs)
            made.append(c)
            out[k] = c
        make.ports = ports
        return out

    yield make
    for c in made:
        c.close()
