"""How a child process of the launcher ends with it (a contract between processes).

formation-swarm starts formation-sitl and formation-companion processes. Each child asks
the kernel for SIGTERM when its parent dies (Linux PR_SET_PDEATHSIG) and also polls its
parent pid. The launcher passes its own pid in FORMATION_PARENT_PID, so a child whose
launcher died before the child reached prctl (it has already been re-parented, perhaps
to pid 1) still knows it is an orphan.
"""
from __future__ import annotations

import ctypes
import os
import signal
from typing import Callable

PARENT_PID_ENV = "FORMATION_PARENT_PID"
PR_SET_PDEATHSIG = 1


def die_with_parent() -> Callable[[], bool]:
    """Arm the death signal; return a poll that is True once the parent has gone."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the poll below still works
        pass
    expected = os.environ.get(PARENT_PID_ENV)
    if expected is not None and expected.isdigit():
        parent = int(expected)
        return lambda: os.getppid() != parent
    parent = os.getppid()
    # Started by hand from a shell that is pid 1 (a container): nothing to watch.
    return lambda: parent != 1 and os.getppid() != parent
