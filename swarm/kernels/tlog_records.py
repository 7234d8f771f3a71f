"""The lockstep tlogs' records for every vehicle and many ticks at once, from the SITL's
own telemetry path: the same fields (sitl.telemetry_rows) packed into the same frames
(sitl.mavlink_pack), each behind its tlog stamp, so a lockstep log and a distributed
one cannot drift apart. Frames as pymavlink packs them for a log (seq 0, unsigned).

``rows_of`` stacks logged ticks' fleet and command arrays (as ``swarm.run.lockstep_tlogs.Tlogs``
sends them) into one ``Rows``; ``records`` makes every due stream's frames and lays them
out vehicle by vehicle, tick by tick, in the order the streams are listed.
"""
from __future__ import annotations

import numpy as np

from messages.mavlink_profile import AUTOPILOT_COMPID
from sitl import mavlink_pack
from sitl.telemetry_rows import FIELDS, GNSS_COLUMNS, Rows, finite_rows, unit_quaternions

_SEQ = 0                        # pack() stamps the link's seq, which only send() advances


def rows_of(ticks, epoch_us: int, sysids, homes, local_origins, boot_offsets_us) -> Rows:
    """``ticks``: (sim time s, fleet arrays, command arrays, personalities) per tick, the
    arrays by the names of Fleet and Commands (the fleet's position and velocity the
    reported ones; with field conditions also the truth and the receivers' rows,
    swarm.run.lockstep_tlogs.field_arrays), personalities (autopilot, custom_mode[, crashed])
    a vehicle (crashed, default False: sitl.vehicle_logic's, HEARTBEAT's MAV_STATE_EMERGENCY).
    Row r is tick r // n, vehicle r % n."""
    n, m = len(sysids), len(ticks)
    t = np.repeat(np.asarray([f["time_s"] for _, f, _, _ in ticks], float), n)
    sim_us = np.rint(np.where(np.isfinite(t), t, 0.0) * 1e6).astype(np.int64)
    boot = (sim_us + np.tile(np.asarray(boot_offsets_us, np.int64), m)) // 1000 & 0xFFFFFFFF

    def stack(get, width=0):
        a = finite_rows(np.concatenate([np.asarray(get(f, c), float).reshape(n, -1)
                                        for _, f, c, _ in ticks]))
        return a if width else a.reshape(-1)

    def attitude(c):    # the command's attitude when it has one a vehicle
        att = c.get("attitude")
        return att if att is not None and len(att) == n else np.zeros((n, 3))

    truth = "true_pos" in ticks[0][1]
    pos = stack(lambda f, c: f["pos_ned_m"], 3)
    vel = stack(lambda f, c: f["vel_ned_mps"], 3)
    if truth:
        gnss = np.concatenate([f["gnss"] for _, f, _, _ in ticks])
        model = ~np.isnan(gnss[:, 0])
        gnss[model, 1:] = finite_rows(gnss[model, 1:])
    else:
        gnss = np.full((n * m, len(GNSS_COLUMNS)), np.nan)
    personality = np.array([(*p, False)[:3] for _, _, _, ps in ticks for p in ps],
                           np.int64).reshape(n * m, 3)
    zeros = np.zeros(n * m, np.int64)
    rows = Rows(
        sysid=np.tile(np.asarray(sysids, np.int64), m), boot_ms=boot, unix_us=epoch_us + sim_us,
        pos=pos, vel=vel, euler=stack(lambda f, c: f["euler_rad"], 3),
        quat=unit_quaternions(stack(lambda f, c: f["quat_wxyz"], 4)),
        rates=stack(lambda f, c: f["rates_body_rps"], 3),
        airspeed=stack(lambda f, c: f["airspeed_mps"]), throttle=stack(lambda f, c: f["throttle"]),
        mode=np.concatenate([np.asarray(c["mode"], np.int64) for _, _, c, _ in ticks]),
        armed=np.concatenate([np.asarray(c["armed"], bool) for _, _, c, _ in ticks]),
        on_ground=np.concatenate([np.asarray(f.get("on_ground", np.zeros(n)), bool).reshape(n)
                                  for _, f, _, _ in ticks]),
        accel_sp=stack(lambda f, c: c["accel_ned_mps2"], 3),
        hold_alt=stack(lambda f, c: c["hold_alt_m"]), hold_speed=stack(lambda f, c: c["hold_speed_mps"]),
        attitude_sp=stack(lambda f, c: attitude(c), 3),
        home=np.tile(np.asarray(homes, float).reshape(n, 3), (m, 1)),
        local_origin=np.tile(np.asarray(local_origins, float).reshape(n, 3), (m, 1)),
        autopilot=personality[:, 0], custom_mode=personality[:, 1],
        true_pos=stack(lambda f, c: f["true_pos"], 3) if truth else pos,
        true_vel=stack(lambda f, c: f["true_vel"], 3) if truth else vel,
        accel_body=stack(lambda f, c: f["accel_body_mps2"], 3) if truth else np.zeros((n * m, 3)),
        wind=np.zeros((n * m, 3)), gnss=gnss, rx_errors=zeros, rx_total=zeros)
    # As the host's rows carry it (sitl.telemetry, telemetry_rows.heartbeat reads it).
    setattr(rows, "crashed", personality[:, 2].astype(bool))
    return rows


def records(due: list[tuple[int, list[int]]], rows: Rows, n: int, stamps_us, origin) -> list[bytes]:
    """Each vehicle's tlog records: for every tick, the streams due then (``due``: (msgid,
    the indices of the ticks it is due at), in logging order), each frame behind its
    tick's stamp (``stamps_us``, one a tick)."""
    frames = []                  # per stream: (tick, vehicle) of each frame
    total = sum(len(ticks) for _, ticks in due) * n
    out = np.zeros((total, mavlink_pack.MAX_FRAME), np.uint8)
    lens = np.zeros(total, np.int64)
    at = 0
    for order, (msgid, ticks) in enumerate(due):
        src = (np.asarray(ticks, np.int64)[:, None] * n + np.arange(n)).reshape(-1)
        msgtype, make = FIELDS[msgid]
        sub = rows.take(src)
        f = len(src)
        mavlink_pack.frames(msgtype, make(sub, origin), f, np.full(f, _SEQ), sub.sysid,
                            AUTOPILOT_COMPID, np.zeros(f, np.uint8), out, lens,
                            np.arange(at, at + f))
        frames.append(np.column_stack([src // n, src % n, np.full(f, order)]))
        at += f
    key = np.concatenate(frames) if frames else np.zeros((0, 3), np.int64)
    by = np.lexsort((key[:, 2], key[:, 0], key[:, 1]))      # vehicle, tick, stream
    vehicle = key[by, 1]
    stamps = mavlink_pack.stamp_bytes(np.asarray(stamps_us, np.int64)[key[by, 0]])
    _, _, rec, rec_at = mavlink_pack.datagrams(out[by], lens[by], vehicle, 2**62, stamps)
    assert rec is not None and rec_at is not None
    data = rec.tobytes()
    first = np.searchsorted(vehicle, np.arange(n + 1))
    return [data[rec_at[first[i]]:rec_at[first[i + 1]]] for i in range(n)]
