"""A telemetry log (.tlog) writer: what QGroundControl and mavproxy write, and what
pymavlink's mavutil and mavlogdump read.

Format: per packet, a big-endian uint64 timestamp in microseconds since the Unix epoch,
then the raw MAVLink frame. Our timestamp is the host's wall-clock epoch at scenario
start plus simulated time, so it increases monotonically, looks like a real date to the
tools, and lines up with ``time_boot_ms`` in a sped-up run.

Records are collected in memory and written whole by ``flush`` (the host calls it every
few ticks) through an unbuffered file, one write() each: a killed process leaves a file
that ends on a record boundary (or, at worst, one torn record at the end, which mavutil
skips).
"""
from __future__ import annotations

import io
import struct
from pathlib import Path

_STAMP = struct.Struct(">Q")
FLUSH_BYTES = 64 * 1024


class TlogWriter:
    def __init__(self, path: str | Path, epoch_us: int):
        self.path = Path(path)
        self.epoch_us = int(epoch_us)
        self._file: io.FileIO | None = open(self.path, "wb", buffering=0)
        self._buf = bytearray()

    def record(self, frame: bytes, sim_time_s: float) -> None:
        self.write_records(self.stamped(frame, sim_time_s))

    def stamped(self, frame: bytes, sim_time_s: float) -> bytes:
        """The record of ``frame`` at ``sim_time_s``: its stamp, then the frame."""
        return _STAMP.pack(self.epoch_us + int(sim_time_s * 1e6)) + frame

    def write_records(self, records: bytes) -> None:
        """Whole records (``stamped``), one after the other."""
        self._buf += records
        if len(self._buf) >= FLUSH_BYTES:
            self.flush()

    def flush(self) -> None:
        if self._buf and self._file is not None:
            self._file.write(self._buf)
            self._buf.clear()

    def close(self) -> None:
        if self._file is not None:
            self.flush()
            self._file.close()
            self._file = None
