"""run --lockstep --watch's feed (swarm.watch.feeds.LockstepWatch) on a real lockstep run:
a frame every 1/FRAME_HZ simulated second, the vehicles where the fleet has them,
paced to the wall clock only when a speedup is asked."""
from __future__ import annotations

import time

import pytest

from messages.distribution import resolve_scenario
from swarm.run.lockstep import run_lockstep
from swarm.scenario import file as scenario_mod
from swarm.watch.feeds import LockstepWatch
from swarm.watch.server import FRAME_HZ

DURATION_S = 3.0


class Frames(LockstepWatch):
    """Keeps every frame the page is sent, and the last fleet positions seen."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.frames: list[dict] = []
        self.server.publish = self.frames.append       # type: ignore[method-assign]

    def observe(self, t_s, fleet, modes):
        self.last = (t_s, fleet.pos_ned_m.copy())
        super().observe(t_s, fleet, modes)


@pytest.mark.parametrize("speedup", [None, 2.0])
def test_lockstep_feed_frames_and_pace(tmp_path, speedup):
    sc = scenario_mod.load(resolve_scenario("paper_v5"))
    w = Frames(sc, "127.0.0.1", 0, speedup)
    try:
        t0 = time.monotonic()
        run_lockstep(sc, tmp_path, DURATION_S, observe=w.observe)
        wall = time.monotonic() - t0
    finally:
        w.close()
    # t = 0, 0.1, ..., 3.0: a frame each tenth of a simulated second.
    assert [f["t_s"] for f in w.frames] == pytest.approx(
        [k / FRAME_HZ for k in range(int(DURATION_S * FRAME_HZ) + 1)], abs=1e-6)
    last = w.frames[-1]
    assert [v["sysid"] for v in last["vehicles"]] == sc.sysids
    assert sum(v["slot"] is not None for v in last["vehicles"]) == 4
    t_end, pos = w.last
    assert t_end == pytest.approx(DURATION_S)
    for v, p in zip(last["vehicles"], pos):
        assert v["pos_ned_m"] == pytest.approx(p.tolist(), abs=0.006)     # rounded to cm
        assert v["mode"] == "offboard"
    if speedup is not None:
        assert wall >= DURATION_S / speedup - 0.05                         # kept to x2
