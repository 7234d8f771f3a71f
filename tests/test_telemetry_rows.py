"""sitl.telemetry_rows + sitl.mavlink_pack: every stream's frames for many vehicles at
once are, byte for byte, what pymavlink's own ``<msg>_encode(...).pack(mav)`` makes of
the same fields (seq, signing and the CRC extra included), in every mode, for both
personalities, signed and unsigned; and the fields are those of the plain per-vehicle
builders (tests/stream_support.py), for values the telemetry cleans or clamps."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import stream_support as ref
from pymavlink.dialects.v20 import ardupilotmega as apm

from messages.mavlink_profile import AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4
from messages.signing import setup_signing, signature_valid
from sitl import mavlink_pack, telemetry, telemetry_rows
from sitl.modes import Mode
from sitl.streams import Geo

ORIGIN = Geo(47.397742, 8.545594, 488.0)
EPOCH_US = 1_767_225_600_000_000
KEY = bytes(range(32))
MODES = list(Mode)


def _fleet(rng, n: int, t: float):
    fleet = SimpleNamespace(
        time_s=t, pos_ned_m=np.column_stack([rng.uniform(-3e3, 3e3, (n, 2)), rng.uniform(-500, 0, n)]),
        vel_ned_mps=rng.normal(0, 20, (n, 3)), euler_rad=rng.uniform(-7, 7, (n, 3)),
        quat_wxyz=rng.normal(size=(n, 4)), rates_body_rps=rng.normal(0, 1, (n, 3)),
        airspeed_mps=rng.uniform(10, 20, n), throttle=rng.uniform(-0.2, 1.2, n),
        accel_body_mps2=rng.normal(0, 5, (n, 3)), wind_ned_mps=rng.normal(0, 4, (n, 3)),
        on_ground=np.arange(n) % 5 == 0)        # some on the ground, armed or not
    # Every mode, so the NAV and attitude cases cannot slip past.
    cmd = SimpleNamespace(mode=np.array([MODES[i % len(MODES)] for i in range(n)], np.int8),
                          armed=np.arange(n) % 4 != 3, accel_ned_mps2=rng.normal(0, 3, (n, 3)),
                          hold_alt_m=rng.uniform(400, 700, n), hold_speed_mps=rng.uniform(12, 18, n),
                          attitude=rng.uniform(-0.5, 0.5, (n, 3)))
    # What the telemetry cleans or clamps: non-finite values, beyond int16 cm/s, signed
    # zeros, an exact 0 and 1 of throttle, a quaternion that cannot be made unit, a
    # payload that truncates to one byte, still air.
    fleet.pos_ned_m[0] = [np.nan, 1e12, -100.0]
    fleet.vel_ned_mps[1] = [400.0, -np.inf, -0.0]
    fleet.throttle[:4] = [-0.0, 0.0, 1.0, np.nan]
    fleet.euler_rad[2] = [-0.0, 0.0, -1e-300]
    fleet.euler_rad[3] = [0.0, 0.0, -2 * np.pi]
    fleet.quat_wxyz[4] = [0.0, 1e-9, 0.0, np.nan]
    fleet.rates_body_rps[4] = 0.0
    fleet.wind_ned_mps[5] = 0.0
    return fleet, cmd


class _Nav:
    """What FleetRows reads of sitl.nav_errors: the estimate and the receivers' rows
    (a fix, NO_FIX, the plant's own state)."""

    def __init__(self, rng, fleet, n: int):
        self.est_pos = fleet.pos_ned_m + rng.normal(0, 2, (n, 3))
        self.est_vel = fleet.vel_ned_mps + rng.normal(0, 0.1, (n, 3))
        g = np.zeros((n, 13))
        g[:, 0] = 3
        g[:, 1] = rng.uniform(0, 0.3, n)
        g[:, 2:5] = fleet.pos_ned_m + rng.normal(0, 2, (n, 3))
        g[:, 5:8] = rng.normal(0, 20, (n, 3))
        g[:, 8:] = [12, 0.8, 1.7, 2.5, 0.2]
        g[0::3] = np.nan               # the plant's own state
        g[1::5] = 0.0                  # receiver off: NO_FIX
        g[2, 0], g[2, 8] = 6, 28       # RTK fixed
        self._g = g

    def gnss_rows(self, now_s):
        return self._g.copy()


def _rows(seed: int, n: int, t: float, autopilot: int):
    rng = np.random.default_rng(seed)
    fleet, cmd = _fleet(rng, n, t)
    field = SimpleNamespace(modelled=True, nav=_Nav(rng, fleet, n))
    homes, local = rng.uniform(-50, 50, (n, 3)), rng.uniform(-50, 50, (n, 3))
    boots = rng.integers(0, 10**8, n)
    rows = telemetry.FleetRows(fleet, cmd, EPOCH_US, homes, local, boots, np.arange(1, n + 1),
                               [autopilot] * n, field=field)
    rows.custom_mode = rng.integers(0, 2**32, n)
    rows.rx_errors = rng.integers(0, 70000, n)
    rows.rx_total = rows.rx_errors + rng.integers(0, 9, n)
    return rows, (fleet, cmd, field, homes, local, boots)


def _view(src, rows, i: int, autopilot: int):
    """The same vehicle as the plain builders see it."""
    fleet, cmd, field, homes, local, boots = src
    est = SimpleNamespace(**vars(fleet))
    est.pos_ned_m, est.vel_ned_mps = field.nav.est_pos, field.nav.est_vel
    v = ref.view_of(ref.FleetSnapshot(est, cmd, EPOCH_US), i, ORIGIN, homes[i], local[i],
                    int(boots[i]))
    clean = telemetry_rows.finite_rows
    v.true_pos_ned_m, v.true_vel_ned_mps = (tuple(clean(fleet.pos_ned_m[i]).tolist()),
                                            tuple(clean(fleet.vel_ned_mps[i]).tolist()))
    v.accel_body_mps2 = tuple(clean(fleet.accel_body_mps2[i]).tolist())
    v.wind_ned_mps = tuple(clean(fleet.wind_ned_mps[i]).tolist())
    g = field.nav.gnss_rows(0.0)[i]
    if not np.isnan(g[0]):
        v.gnss = ref.GnssReport(int(g[0]), float(g[1]), tuple(g[2:5].tolist()),
                                tuple(g[5:8].tolist()), int(g[8]), float(g[9]), float(g[10]),
                                float(g[11]), float(g[12]))
    v.autopilot, v.custom_mode = autopilot, int(rows.custom_mode[i])
    v.rx_errors, v.rx_total = int(rows.rx_errors[i]), int(rows.rx_total[i])
    return v


def _link(sysid: int, seq: int, signed: bool, timestamp: int):
    m = apm.MAVLink(None, srcSystem=sysid, srcComponent=1)
    m.seq = seq
    if signed:
        setup_signing(m, KEY, 3)
        m.signing.timestamp = timestamp
    return m


@pytest.mark.parametrize("autopilot", [AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT])
@pytest.mark.parametrize("signed", [False, True])
def test_every_stream_packs_as_pymavlink_and_carries_the_builders_fields(autopilot, signed):
    n = 3 * len(MODES)
    for seed, t in ((1, 0.0), (2, 12.345678), (3, 4.5e6)):
        rows, src = _rows(seed, n, t, autopilot)
        for msgid, (msgtype, make) in telemetry_rows.FIELDS.items():
            out = np.zeros((n, mavlink_pack.MAX_FRAME), np.uint8)
            lens = np.zeros(n, np.int64)
            seq = (np.arange(n) * 37 + msgid) % 256
            stamps = 10**11 + np.arange(n) * 1000
            mavlink_pack.frames(msgtype, make(rows, ORIGIN), n, seq, rows.sysid, 1,
                                np.full(n, signed, np.uint8), out, lens, np.arange(n))
            if signed:
                mavlink_pack.sign(out, lens, np.arange(n), KEY, 3, stamps)
            builder = getattr(ref, msgtype.msgname.lower())
            for i in range(n):
                got = out[i, :lens[i]].tobytes()
                m = _link(int(rows.sysid[i]), int(seq[i]), signed, int(stamps[i]))
                fields = telemetry.message(msgid, rows, ORIGIN, i)
                encode = getattr(m, msgtype.msgname.lower() + "_encode")
                want = encode(*[getattr(fields, f) for f in msgtype.fieldnames]).pack(m)
                assert got == want, (msgtype.msgname, i, Mode(rows.mode[i]).name)
                if signed:
                    assert signature_valid(KEY, got)
                plain = builder(_view(src, rows, i, autopilot))
                if plain is not None:        # None: another personality's message
                    m = _link(int(rows.sysid[i]), int(seq[i]), signed, int(stamps[i]))
                    assert plain.pack(m) == want, (msgtype.msgname, i, Mode(rows.mode[i]).name)


def test_x25_is_crc16_mcrf4xx_as_pymavlink_computes_it():
    from pymavlink.generator.mavcrc import x25crc

    # The catalogued check value of CRC-16/MCRF4XX: "123456789" -> 0x6F91; and the
    # empty prefix leaves the initial 0xFFFF.
    rows = np.frombuffer(b"123456789", np.uint8).reshape(1, 9).repeat(2, axis=0)
    assert mavlink_pack.x25_rows(rows, np.array([9, 0])).tolist() == [0x6F91, 0xFFFF]
    rng = np.random.default_rng(9)
    rows = rng.integers(0, 256, (300, 280), np.uint8)
    lengths = rng.integers(0, 281, 300)
    want = [x25crc(rows[r, :lengths[r]].tobytes()).crc for r in range(300)]
    assert mavlink_pack.x25_rows(rows, lengths).tolist() == want


def test_datagrams_keep_each_links_frames_together_and_under_the_size():
    lens = np.array([300, 300, 300, 300, 300, 40, 1500, 20])
    link = np.array([0, 0, 0, 0, 0, 1, 1, 2])
    out = np.zeros((len(lens), mavlink_pack.MAX_FRAME + 1500), np.uint8)
    for f, n in enumerate(lens):
        out[f, :n] = f + 1
    stamps = mavlink_pack.stamp_bytes(np.arange(len(lens)) + 7)
    buf, dg, rec, at = mavlink_pack.datagrams(out, lens, link, 1472, stamps)
    # 4 x 300 = 1200 fits 1472, a fifth would not; a frame alone may be larger.
    assert dg.tolist() == [[0, 1200, 4, 0], [1200, 1500, 1, 0], [1500, 1540, 1, 1],
                           [1540, 3040, 1, 1], [3040, 3060, 1, 2]]
    assert buf.tobytes() == b"".join(bytes([f + 1]) * int(n) for f, n in enumerate(lens))
    assert rec.tobytes() == b"".join((f + 7).to_bytes(8, "big") + bytes([f + 1]) * int(n)
                                     for f, n in enumerate(lens))
    assert at.tolist() == np.r_[0, np.cumsum(lens + 8)].tolist()


def test_a_hosts_datagrams_are_pymavlinks_frames_of_each_tick_signed_and_numbered():
    """The whole host path (schedule, rows, packer, seq, signing, datagrams) over real
    loopback UDP: every frame that arrives is what pymavlink packs of that tick's fields
    for that link (its seq, its signature), seq counting on by one a frame per link."""
    import socket

    from messages.distribution import DEFAULT_AIRFRAME, DEFAULT_AUTOPILOT
    from sitl.airframe import load_airframe
    from sitl.autopilot import load_autopilot
    from sitl.launch import LinkOptions, build_host
    from sitl.scenario_file import DEFAULT_ORIGIN, ScenarioSpec, VehicleSpec

    n = 3
    sinks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n + 1)]
    host = None
    try:
        for s in sinks:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        ports = [s.getsockname()[1] for s in sinks]
        vehicles = [VehicleSpec(k + 1, np.array([60.0 * k, 0.0, -100.0]), companion_port=ports[k],
                                gcs_port=ports[n], firmware="ardupilot" if k == 1 else None)
                    for k in range(n)]
        host = build_host(ScenarioSpec(DEFAULT_ORIGIN, vehicles), load_airframe(DEFAULT_AIRFRAME),
                          load_autopilot(DEFAULT_AUTOPILOT), links=LinkOptions(), signing_key=KEY)
        last_seq: dict = {}
        checked = set()
        for _ in range(60):
            host.fleet.step(host.cmd, host.fleet.dt_s)
            host._snapshot()
            for port, s in zip(ports, sinks):
                while True:
                    try:
                        data, addr = s.recvfrom(4096)
                    except BlockingIOError:
                        break
                    at = 0
                    while at < len(data):
                        plen = data[at + 1]
                        frame = data[at:at + 12 + plen + 13]
                        at += len(frame)
                        sysid, seq = frame[5], frame[4]
                        msgid = int.from_bytes(frame[7:10], "little")
                        link_id, stamp = frame[-13], int.from_bytes(frame[-12:-6], "little")
                        key = (sysid, port)
                        assert seq == (last_seq.get(key, seq - 1) + 1) & 0xFF, key
                        last_seq[key] = seq
                        ep = host.endpoints[sysid - 1]
                        m = _link(sysid, seq, True, stamp)
                        m.signing.link_id = link_id
                        assert frame == host.telemetry.message(ep, msgid).pack(m), (sysid, msgid)
                        checked.add((msgid, ep.control.autopilot))
        # Every stream of both links (GPS_GLOBAL_ORIGIN is sent when asked for), on both
        # personalities' vehicles.
        assert {m for m, _ in checked} == set(telemetry_rows.FIELDS) - {
            telemetry_rows.msgid_of("GPS_GLOBAL_ORIGIN")}
        assert {a for _, a in checked} == {AUTOPILOT_PX4, AUTOPILOT_ARDUPILOT}
    finally:
        if host is not None:
            host.close()
        for s in sinks:
            s.close()
