"""The lockstep runner's tlogs: what they hold, the logged ticks, and the child that writes them."""
from __future__ import annotations

from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from sitl.tlog import TlogWriter
from swarm import children
from swarm.kernels import tlog_records

# What the lockstep tlogs hold, as (message id, Hz), in the order a tick's records are
# written: enough for the figures and metrics and for a person opening the log in a
# ground station.
LOG_STREAMS = ((mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 25.0),
               (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5.0), (mav.MAVLINK_MSG_ID_ATTITUDE, 10.0),
               (mav.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 10.0),
               (mav.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0), (mav.MAVLINK_MSG_ID_VFR_HUD, 5.0),
               (mav.MAVLINK_MSG_ID_HEARTBEAT, 1.0), (mav.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0))


# Lockstep logs are stamped from a fixed date, not the wall clock, so that two runs of a
# scenario write byte-identical files (2026-01-01T00:00:00Z + simulated time).
LOCKSTEP_EPOCH_US = 1_767_225_600_000_000


# What a run held in memory logs (a campaign's, swarm.campaign.rows): what the metrics read
# (swarm.report.logs: GLOBAL_POSITION_INT and, with field conditions, SIM_STATE), at the rates
# of a written log, so that its tracks are those of a run folder's tlogs, bit for bit.
METRIC_STREAMS = ((mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 25.0),)
METRIC_FIELD_STREAMS = ((mav.MAVLINK_MSG_ID_SIM_STATE, 10.0),)


class MemoryTlog:
    """What _TlogBatch asks of a TlogWriter, over a bytearray: the records as a file
    would hold them."""

    def __init__(self, epoch_us: int):
        self.epoch_us = int(epoch_us)
        self.data = bytearray()

    def write_records(self, records: bytes) -> None:
        self.data += records

    def close(self) -> None:
        pass


class Tlogs:
    """The vehicles' tlogs. Building and packing the messages (67 a vehicle-second) cost a
    101-vehicle run a fifth of its time, so a child (swarm.children) does it on the other core, and
    packs them all at once (swarm.kernels.tlog_records) from each logged tick's fleet arrays: the
    same bytes as the builders in the same order (which it does here where there is no
    fork)."""

    def __init__(self, paths, sysids, homes, origin, every, frames):
        self._args = (paths, sysids, homes, origin, every, frames)
        self._conn: Any = None      # multiprocessing's Connection and Process
        self._child: Any = None
        self._here: _TlogBatch | None = None
        # In memory (a campaign's worker, one a core already): packed here, no child.
        ctx = children.context() if None not in paths else None
        if ctx is None:
            self._here = _TlogBatch(*self._args)
            return
        self._stack = _TickStack(BATCH_TICKS)
        receive, self._conn = ctx.Pipe(duplex=False)
        _widen(self._conn)
        self._child = ctx.Process(target=_log_child, args=(receive, *self._args), daemon=True,
                                  name="lockstep log writer")
        # The run starts at once; what it logs meanwhile waits in the pipe.
        self._starting = children.start_soon(self._child, closing=(receive,))

    def write(self, k: int, t: float, fleet, cmd, personalities, truth=None) -> None:
        # The arrays the streams read: to the child pickled as arrays (a FleetSnapshot's
        # lists of floats cost the parent ten times more to send), here copied (the fleet
        # steps in place before the batch is packed).
        arrays = ({a: getattr(fleet, a) for a in _FLEET_ARRAYS} | (truth or {}),
                  {a: getattr(cmd, a) for a in _COMMAND_ARRAYS if hasattr(cmd, a)})
        if self._here is not None:
            self._here.add(k, t, tuple({a: np.array(v) for a, v in d.items()} for d in arrays),
                           personalities)
            return
        self._stack.add(k, t, arrays, personalities)
        if self._stack.full:
            self._send(self._stack.take())

    def _send(self, item) -> None:
        try:
            self._conn.send(item)
        except (BrokenPipeError, ConnectionResetError):
            self._starting.wait(CHILD_START_TIMEOUT_S)    # raises if it never started
            raise RuntimeError(f"the lockstep log writer died (exit code "
                               f"{self._child.exitcode}); the tlogs are incomplete") from None

    def memory(self) -> dict[int, bytes] | None:
        """Each vehicle's log, sysid -> bytes, where they were kept in memory."""
        if self._here is None or not isinstance(self._here.writers[0], MemoryTlog):
            return None
        return {s: bytes(w.data) for s, w in zip(self._here.sysids, self._here.writers)}

    def close(self) -> None:
        if self._here is not None:
            self._here.close()
            return
        if self._conn is not None:
            try:
                if self._stack.ticks:
                    self._send(self._stack.take())
                self._conn.send(None)
            except (BrokenPipeError, ConnectionResetError):
                pass
            self._conn.close()
            self._conn = None
            self._starting.wait(CHILD_START_TIMEOUT_S)    # raises if it never started
            self._child.join()
            if self._child.exitcode != 0:
                raise RuntimeError(f"the lockstep log writer failed (exit code "
                                   f"{self._child.exitcode}); the tlogs are incomplete")


class _TickStack:
    """Logged ticks' arrays stacked for one send to the log child, each name's rows of
    ``size`` ticks in one array: pickled tick by tick, a dozen arrays of five rows cost
    the parent more than the child spent packing them. What is not an array (the
    fleet's time) is kept as it is."""

    def __init__(self, size: int):
        self.size = size
        self.ticks: list = []          # (k, t, personalities) of each tick stacked
        self._rows: tuple = ()         # per dict: name -> (size, ...) array or list

    @property
    def full(self) -> bool:
        return len(self.ticks) >= self.size

    def add(self, k: int, t: float, arrays: tuple, personalities) -> None:
        j = len(self.ticks)
        if j == 0:
            self._rows = tuple({a: np.empty((self.size, *np.shape(v)), np.asarray(v).dtype)
                                if isinstance(v, np.ndarray) else [None] * self.size
                                for a, v in d.items()} for d in arrays)
        for rows, d in zip(self._rows, arrays):
            for a, v in d.items():
                rows[a][j] = v
        self.ticks.append((k, t, personalities))

    def take(self) -> tuple:
        """What goes down the pipe: (ticks, each dict's stacked rows), and empty again."""
        m = len(self.ticks)
        item = (self.ticks, tuple({a: r[:m] for a, r in rows.items()} for rows in self._rows))
        self.ticks, self._rows = [], ()
        return item


def unstacked(item):
    """_TickStack.take's item as the ticks it holds: (k, t, arrays, personalities)."""
    ticks, stacked = item
    for j, (k, t, personalities) in enumerate(ticks):
        yield k, t, tuple({a: r[j] for a, r in rows.items()} for rows in stacked), personalities


CHILD_START_TIMEOUT_S = 120.0   # the fork server's preload, on a machine that is very busy

# A logged tick's arrays are 22 kB for 101 vehicles: the default 64 kB pipe filled while
# the child packed a batch, and the parent stopped at send() (0.7 s of a run); a pipe
# that holds a batch and more lets the parent run on.
PIPE_BYTES = 1 << 20


def _widen(conn) -> None:
    """The pipe behind ``conn`` made PIPE_BYTES deep where the system allows (Linux: up
    to /proc/sys/fs/pipe-max-size, 1 MiB by default); elsewhere left as it is."""
    try:
        import fcntl
        fcntl.fcntl(conn.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
    except (ImportError, AttributeError, OSError):
        pass


# What sitl.telemetry.FleetRows reads of a Fleet and its Commands.
_FLEET_ARRAYS = ("time_s", "pos_ned_m", "vel_ned_mps", "euler_rad", "quat_wxyz", "rates_body_rps",
                 "airspeed_mps", "throttle", "on_ground")
_COMMAND_ARRAYS = ("mode", "armed", "accel_ned_mps2", "hold_alt_m", "hold_speed_mps", "attitude")
# Logged ticks packed at once: numpy's per-call cost spread over this many ticks' rows.
BATCH_TICKS = 50


class _TlogBatch:
    """The open tlogs and the logged ticks not yet written. Every BATCH_TICKS ticks (and
    at close) each stream's records for all of them are made at once (swarm.kernels.tlog_records);
    each vehicle's file then gets its records tick by tick in LOG_STREAMS order, as one
    write."""

    def __init__(self, paths, sysids, homes, origin, every, frames):
        self.writers: list[Any] = [TlogWriter(p, LOCKSTEP_EPOCH_US) if p is not None
                                   else MemoryTlog(LOCKSTEP_EPOCH_US) for p in paths]
        self.sysids, self.homes, self.origin, self.every, self.frames = (
            sysids, homes, origin, every, frames)
        self.pending: list = []

    def add(self, k: int, t: float, arrays, personalities) -> None:
        self.pending.append((k, t, arrays, personalities))
        if len(self.pending) >= BATCH_TICKS:
            self.flush()

    def flush(self) -> None:
        pending, self.pending = self.pending, []
        if not pending:
            return
        due = [(msgid, [m for m, (k, *_) in enumerate(pending) if k % every == 0])
               for msgid, every in self.every.items()]
        rows = tlog_records.rows_of([(t, *arrays, ps) for _, t, arrays, ps in pending],
                                 LOCKSTEP_EPOCH_US, self.sysids, self.homes,
                                 [o for o, _ in self.frames], [b for _, b in self.frames])
        stamps = [LOCKSTEP_EPOCH_US + int(t * 1e6) for _, t, _, _ in pending]   # TlogWriter's
        recs = tlog_records.records([(m, d) for m, d in due if d], rows, len(self.writers), stamps,
                                 self.origin)
        for writer, data in zip(self.writers, recs):
            writer.write_records(data)

    def close(self) -> None:
        try:
            self.flush()
        finally:
            for writer in self.writers:
                writer.close()


class Reported:
    """A Fleet's arrays with the reported position and velocity in place of the plant's."""

    def __init__(self, fleet, pos, vel):
        self._fleet, self.pos_ned_m, self.vel_ned_mps = fleet, pos, vel

    def __getattr__(self, name):
        return getattr(self._fleet, name)


# Logged beside LOG_STREAMS when field conditions are modelled (sitl.field): the truth
# (SIM_STATE, as the SITL's GCS link carries it) and the receiver's raw fix.
FIELD_LOG_STREAMS = ((mav.MAVLINK_MSG_ID_SIM_STATE, 10.0), (mav.MAVLINK_MSG_ID_GPS_RAW_INT, 5.0))


def field_arrays(field, fleet) -> dict:
    """What the field's log streams need of one tick, as arrays (the log child has no
    Field): the truth, and the receivers' rows (NaN: passthrough)."""
    return {"true_pos": fleet.pos_ned_m, "true_vel": fleet.vel_ned_mps,
            "accel_body_mps2": fleet.accel_body_mps2, "wind_ned_mps": fleet.wind_ned_mps,
            "gnss": field.nav.gnss_rows(fleet.time_s)}


def _log_child(conn, *args) -> None:
    batch = _TlogBatch(*args)
    try:
        while (item := conn.recv()) is not None:
            for tick in unstacked(item):
                batch.add(*tick)
    except EOFError:        # the parent died: keep what was written
        pass
    finally:
        batch.close()
