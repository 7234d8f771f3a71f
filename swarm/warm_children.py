"""The lockstep log writer's compiled kernels, loaded in the fork server (which imports
this module: swarm.children.PRELOAD), so that every writer forked from it has them.

In a fresh process numba's first call of any kernel loads its typing and lowering
registries (a quarter of a second, scipy.linalg's import among them), then that
kernel's cache. The writer did this as it started, on the core that its run's figure
painter shares with it while the run itself keeps the other busy; the fork server does
it while the launcher is still importing, on a core that is idle then.

Last, the server's heap (everything imported and loaded so far) is frozen, as the gc
module's documentation advises before forking: no child's collection walks it (nor
writes its pages, which the children share with the server until then), and the
server's own exit does not either (which kept a run's output pipe open a quarter of a
second after the launcher had exited).
"""
from __future__ import annotations

import gc

import numpy as np
from pymavlink.dialects.v20 import common as mav

from sitl import fix_kernels, mavlink_pack
from sitl.streams import Geo

# The kernels called with the argument types the writer calls them with.
mavlink_pack.x25_rows(np.zeros((1, 8), np.uint8), np.array([4], np.int64))
fix_kernels.geodetic_rows(np.zeros((1, 3)), np.zeros((1, 3)), Geo(0.0, 0.0, 0.0))
_out, _lens = np.zeros((1, mavlink_pack.MAX_FRAME), np.uint8), np.zeros(1, np.int64)
mavlink_pack.frames(mav.MAVLink_system_time_message, {}, 1, [0], [1], 1, [0], _out, _lens, [0])
mavlink_pack.datagrams(_out, _lens, np.zeros(1, np.int64), 2**62, mavlink_pack.stamp_bytes([0]))

gc.freeze()
