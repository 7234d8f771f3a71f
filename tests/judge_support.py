"""Formation errors worked out from the tlogs' tracks alone, independent of swarm.report.metrics:
distances between logged positions, each follower against its leader in the graph, and
the closest pair of any two vehicles; and a distributed run's verdict without its pace."""
from __future__ import annotations

import itertools

import numpy as np


def judged(sc, tracks, from_s: float):
    """Worst |distance to leader - d_e| per follower, and the closest pair, from from_s."""
    t_end = min(tr.t_s[-1] for tr in tracks.values())
    t = np.arange(from_s, t_end, 0.1)
    pos = {s: tr.at(t)[0] for s, tr in tracks.items()}
    worst = {}
    for node in sc.companion.graph.nodes:
        if node.leader is not None:
            d = np.linalg.norm(pos[node.leader] - pos[node.sysid], axis=1)
            worst[node.name] = float(np.max(np.abs(d - node.slot.d_e_m)))
    closest = min(float(np.min(np.linalg.norm(pos[a] - pos[b], axis=1)))
                  for a, b in itertools.combinations(pos, 2))
    return worst, closest


def criteria_failures(m: dict) -> list[str]:
    """A distributed run's failed criteria, its pace aside (metrics.json's
    ``pace_failure``, which the launcher adds to ``failures``). A test of the formation or
    of a fault judges those, not how much of the asked speed-up a shared machine kept:
    the simulation runs on its own clock either way, and the pace is printed (-s)."""
    pace = m.get("pace_failure")
    if pace:
        print(f"\n(not judged here: {pace})")
    return [f for f in m["failures"] if f != pace]
