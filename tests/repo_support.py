"""Where the repository is, and which processes a test left behind."""
from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
AIRFRAME_TOML = REPO / "configs" / "airframes" / "paper_mav.toml"
AUTOPILOT_TOML = REPO / "configs" / "autopilot.toml"


def our_processes(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (a test's private path):
    how a test proves a run left nothing behind."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if marker in cmdline:
            found.append(cmdline)
    return found
