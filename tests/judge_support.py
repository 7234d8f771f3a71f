"""Formation errors worked out from the tlogs' tracks alone, independent of swarm.metrics:
distances between logged positions, each follower against its leader in the graph, and
the closest pair of any two vehicles."""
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
