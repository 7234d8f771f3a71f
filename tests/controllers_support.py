"""Controllers for the compiled controllers' tests (tests/test_compiled_controllers.py): one
graph in front mode and in leader mode, and a random flight that exercises every path
of a compiled decision."""
from __future__ import annotations

import numpy as np

from companion.controller import FormationController
from companion.graph import load_graph
from companion.trajectory import StraightLevel

# B1 main leader; a front-mode chain 1 <- 2 <- 4 <- 6 on the left, 1 <- 3 <- 5 on the right.
DOC = {"formation": {"d_e_m": 10.0}, "vehicles": [
    {"sysid": 1, "name": "B1"},
    {"sysid": 2, "leader": 1, "az_cmd_deg": 20.0}, {"sysid": 3, "leader": 1, "az_cmd_deg": -20.0},
    {"sysid": 4, "leader": 2, "az_cmd_deg": 20.0}, {"sysid": 5, "leader": 3, "az_cmd_deg": -20.0},
    {"sysid": 6, "leader": 4, "az_cmd_deg": 20.0, "el_cmd_deg": 3.0}]}


# The same vehicles in leader mode: every follower on B1 at its composed slot, where the
# leader-weight blend (FormationController.update) never applies.
LEADER_DOC = {**DOC, "formation": {"d_e_m": 10.0, "mode": "leader"}}


def controllers(params, doc=DOC):
    graph = load_graph(doc)
    traj = StraightLevel(np.array([0.0, 0.0, -100.0]), 15.0, 0.0)
    out = [FormationController(s, graph, params, traj if s == 1 else None, 0.5)
           for s in graph.sysids]
    for c in out:
        c.start_utc_s = 100.0
    return out




def random_flight(n_ticks: int = 200, seed: int = 3):
    """Ticks of a random flight of DOC's six vehicles at 50 Hz, as (has_fix, times,
    pos, vel): missing fixes, a late vehicle, a leader whose fixes stop (its followers
    walk up the chain, then hold), vehicles close enough to push apart."""
    rng = np.random.default_rng(seed)
    n = len(DOC["vehicles"])
    slots = np.array([[0, 0], [-9.4, -3.4], [-9.4, 3.4], [-18.8, -6.8], [-18.8, 6.8], [-28.2, -10.3]])
    for k in range(n_ticks):
        t = 100.0 + 0.02 * k
        has = rng.random(n) > 0.1
        has[5] &= k > 20                        # B6 appears late (the peers' order changes)
        has[1] &= not 80 <= k < 140             # B2 goes silent: B4 walks up to B1, then...
        has[0] &= not 110 <= k < 170            # ...B1 too: B2's followers hold
        times = t + rng.uniform(-0.004, 0.004, n)
        pos = np.column_stack([slots + [15.0 * (t - 100.0), 0.0] + rng.normal(0, 2.5, (n, 2)),
                               -100 + rng.normal(0, 1, n)])
        vel = rng.normal([15, 0, 0], [1, 1, 0.3], (n, 3))
        yield has, times, pos, vel
