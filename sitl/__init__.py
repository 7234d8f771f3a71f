"""sitl: the 6-DOF MAV, its BTT autopilot and the MAVLink vehicle (formation-sitl).

The numba kernels are cached on disk, but numba keys each cached function on its own
file only: a change to a callee in another module (autopilot.py under fleet.py's
step_fleet) would leave a stale kernel. The cache directory is therefore keyed on a hash
of every source file in this package, set before numba is first imported here; so are
the trims (sitl.trim.trim_level_cached).
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

# The vehicles' numpy work is 3-vectors and small arrays: OpenBLAS worker threads buy
# nothing and cost a thread per core. They are also the likeliest holders of the futex
# a SIGTERMed formation-sitl was once found stuck on at exit, all threads in
# futex_do_wait, after its launcher's SIGKILL. One thread, unless the user chose.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _sources_digest() -> str:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(here.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


SOURCES_DIGEST = _sources_digest()


def cache_dir(kind: str) -> Path:
    """Where ``kind`` ("numba", "trim") is cached for this package's sources exactly."""
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return base / "formation-flight" / f"{kind}-{SOURCES_DIGEST}"


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir("numba"))
    try:
        import numba.core.config as _numba_config
        # numba reads the variable once, at its own import; set the module value too.
        _numba_config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]  # type: ignore[attr-defined]
    except ImportError:  # numba missing: the import error surfaces where it is used
        pass
