"""Own fix supervision (companion.fix): the vehicle placed in the swarm's frame and clock
from GLOBAL_POSITION_INT and SYSTEM_TIME, or not at all, on hand-worked numbers; then
the real companion against the fake autopilot over loopback UDP and Zenoh: for each bad
input (position absent, stale, jumped 100 m; clock absent, stale, stepped 10 s) it flies
no setpoint and publishes no state, says why in its status, and counts it."""
from __future__ import annotations

import math
import time

import pytest
from companion_support import BusWatcher, swarm_id, wait_for, write_scenario

from companion.fix import FixSupervisor, Origin, place_global_position
from messages.bus import decode_state

O47 = Origin(47.0, 8.0, 0.0)
UTC0_US = 1_767_225_600_000_000           # 2026-01-01T00:00:00Z
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)
S47 = math.sin(math.radians(47.0))
M_DEG = A * (1 - E2) / (1 - E2 * S47 ** 2) ** 1.5 * math.pi / 180   # 111 170.8 m per deg lat
N_DEG = A / math.sqrt(1 - E2 * S47 ** 2) * math.cos(math.radians(47.0)) * math.pi / 180  # 76 056.0


def _gpi(sup, boot_ms, north_m, east_m=0.0, vn=15.0, wall_s=0.0):
    """A GLOBAL_POSITION_INT north_m/east_m of the origin, 100 m up, flying north."""
    return sup.on_global_position(boot_ms, round((47.0 + north_m / M_DEG) * 1e7),
                                  round((8.0 + east_m / N_DEG) * 1e7), 100_000,
                                  round(vn * 100), 0, 0, wall_s)


def test_placement_of_global_position_int_by_hand():
    # 90e-7 deg of latitude is 90e-7 * 111 170.8 = 1.0005 m north; 132e-7 deg of
    # longitude 1.0039 m east; 100 m up (the tangent plane drops 0.1 mm at 1.4 m: nil).
    pos, vel, lat, lon, alt = place_global_position(O47, 470_000_090, 80_000_132, 100_000, 1500, -20, -100)
    assert pos == pytest.approx([90e-7 * M_DEG, 132e-7 * N_DEG, -100.0], abs=1e-4)
    assert vel == pytest.approx([15.0, -0.2, -1.0], abs=1e-5)
    assert (lat, lon, alt) == pytest.approx((47.000009, 8.0000132, 100.0), abs=1e-12)


def test_clock_from_system_time_and_no_clock_before_it():
    sup = FixSupervisor(O47)
    assert _gpi(sup, 40_000, 0.0) is None and sup.state == "no_clock"
    sup.on_system_time(UTC0_US, 40_000, host_utc_s=UTC0_US / 1e6 + 0.25)
    fix = _gpi(sup, 40_500, 7.5)
    # UTC = boot + (utc - boot at SYSTEM_TIME) = 2026-01-01T00:00:00.5Z
    assert fix is not None and fix.time_utc_s == 1_767_225_600.5 and sup.state == "ok"
    assert sup.skew_ms == 250
    sup.on_system_time(0, 41_000, host_utc_s=0.0)        # ArduPilot without GNSS time
    sup.on_system_time(3_600_000_000, 41_000, 0.0)       # 1970 + 1 h: a clock never set
    assert sup.counters["clock_unset"] == 2 and _gpi(sup, 41_000, 15.0) is not None


def test_a_10_s_clock_step_holds_until_three_system_times_confirm_it():
    sup = FixSupervisor(O47)
    sup.on_system_time(UTC0_US, 40_000, 0.0)
    assert _gpi(sup, 40_020, 0.3) is not None
    sup.on_system_time(UTC0_US + 11_000_000, 41_000, 0.0)   # UTC says 1 s later + 10 s
    assert _gpi(sup, 41_020, 15.3) is None and sup.state == "clock_step"
    sup.on_system_time(UTC0_US + 2_000_000, 42_000, 0.0)    # back on the old clock: an outlier
    fix = _gpi(sup, 42_020, 30.3)
    assert fix is not None and fix.time_utc_s == pytest.approx(1_767_225_602.02)
    for k in range(3):                                      # now it stays: a real step
        sup.on_system_time(UTC0_US + (13 + k) * 1_000_000, (43 + k) * 1000, 0.0)
        got = _gpi(sup, (43 + k) * 1000 + 20, 45.3 + 15 * k)
        assert (got is None) == (k < 2), k
    assert got.time_utc_s == pytest.approx(1_767_225_615.02) and sup.counters["clock_steps"] == 2
    assert sup.counters["clock_reanchored"] == 1


def test_stale_clock_and_stale_or_repeated_position():
    sup = FixSupervisor(O47)
    sup.on_system_time(UTC0_US, 40_000, 0.0)
    assert _gpi(sup, 40_020, 0.3) is not None
    assert _gpi(sup, 40_020, 0.3) is None and sup.state == "stale_position"   # repeated
    assert _gpi(sup, 44_980, 74.7) is not None                               # 4.98 s: fine
    assert _gpi(sup, 45_020, 75.3) is None and sup.state == "stale_clock"    # 5.02 s > 5 s
    sup.on_system_time(UTC0_US + 6_000_000, 46_000, 0.0)
    # A fix 0.6 s behind the vehicle's own clock (a relay replaying a buffer): stale.
    assert _gpi(sup, 45_400, 81.0) is None and sup.state == "stale_position"
    assert _gpi(sup, 46_020, 90.3) is not None and sup.state == "ok"


def test_a_100_m_jump_holds_a_glitch_is_forgotten_a_new_track_taken_after_1_s():
    sup = FixSupervisor(O47)
    sup.on_system_time(UTC0_US, 40_000, 0.0)
    t = 40_000
    for k in range(5):
        t += 20
        assert _gpi(sup, t, 0.3 * (k + 1)) is not None
    # 20 ms later it should be 1.8 m north; it says 100 m east of that (gate 20 m).
    assert _gpi(sup, t + 20, 1.8, 100.0) is None and sup.state == "position_jump"
    assert _gpi(sup, t + 40, 2.1) is not None and sup.state == "ok"   # the old track: a glitch
    t += 40
    north = 2.1
    taken = []
    for _ in range(60):                                  # the new track, 1.2 s of it
        t += 20
        north += 0.3
        taken.append(_gpi(sup, t, north, 100.0) is not None)
    # Held for the first second of the new track (50 fixes after its first), then taken.
    assert taken.index(True) == 50 and all(taken[50:])
    assert sup.counters["fix_jumps"] == 2 and sup.counters["fix_reanchored"] == 1


def test_absent_position_by_the_wall_clock():
    sup = FixSupervisor(O47)
    sup.on_system_time(UTC0_US, 40_000, 0.0)
    assert _gpi(sup, 40_020, 0.3, wall_s=100.0) is not None
    sup.check_absent(101.0)
    assert sup.state == "ok"
    sup.check_absent(101.01)
    assert sup.state == "no_position"


# ------------------------------------------------ the real companion, real UDP and Zenoh

FAULTS = ["position_absent", "position_stale", "position_jump", "clock_absent", "clock_stale",
          "clock_step"]


@pytest.mark.parametrize("fault", FAULTS)
def test_companion_holds_and_says_why_on_a_bad_fix(tmp_path, companions, fault):
    path = write_scenario(tmp_path / "s.toml", swarm_id(), [1],
                          companion={"link_timeout_s": 5.0})
    c = companions(path, [1])[1]
    watcher = BusWatcher(c.scenario.swarm_id, list(companions.ports.values()))
    fake = c.fake
    try:
        t = 1.0
        if fault != "clock_absent":
            for _ in range(5):
                t += 0.02
                c.fly(t)
        n_sp, n_seq = len(fake.setpoints), c.node.seq

        sent = [0]

        def send_bad(t):
            sent[0] += 1
            fake.heartbeat()
            if fault == "position_absent":
                fake.fix(t, c.pos(t), c.vel, with_global=False, with_time=False)
            elif fault == "position_stale":       # 0.6 s behind its own SYSTEM_TIME
                fake.system_time(t)
                fake.global_position(t, c.pos(t - 0.6), c.vel, boot_ms=fake.boot_ms(t - 0.6))
            elif fault == "position_jump":        # 100 m east of where it flies
                fake.fix(t, c.pos(t) + [0.0, 100.0, 0.0], c.vel, with_time=False)
            elif fault == "clock_absent":
                fake.fix(t, c.pos(t), c.vel, with_time=False)
            elif fault == "clock_stale":          # SYSTEM_TIME stopped 5 s ago and more
                fake.fix(t + 5.1, c.pos(t + 5.1), c.vel, with_time=False)
            elif fault == "clock_step":           # its UTC jumps 10 s
                if sent[0] == 1:
                    fake.system_time(t, utc_error_s=10.0)
                fake.fix(t, c.pos(t), c.vel, with_time=False)
        want = {"position_absent": "no_position", "position_stale": "stale_position",
                "position_jump": "position_jump", "clock_absent": "no_clock",
                "clock_stale": "stale_clock", "clock_step": "clock_step"}[fault]

        def refused():
            nonlocal t
            t += 0.02
            send_bad(t)
            for _ in range(10):
                c.step()
            return c.link.fix.state == want
        wait_for(refused, 5.0 if fault == "position_absent" else 3.0, f"the fix refused: {want}")
        def said():
            st = watcher.status(1)
            return st if st is not None and st.fix == want else None

        last = [time.monotonic()]

        def keep_sending():
            # Vehicle time at the wall's pace here: the status comes at 2 Hz of wall time,
            # and a jump is re-anchored after 1 s of vehicle time.
            nonlocal t
            c.step()
            if time.monotonic() - last[0] >= 0.02:
                last[0] = time.monotonic()
                t += 0.02
                send_bad(t)
        status = wait_for(said, 3.0, f"status fix = {want}", keep_sending)
        # nothing flown or shared
        assert len(fake.setpoints) == n_sp and c.node.seq == n_seq, dict(c.link.fix.counters)
        counter = {"position_stale": "fix_stale", "position_jump": "fix_jumps",
                   "clock_step": "clock_steps"}.get(fault)
        if counter:
            assert status.counters[counter] >= 1
        watcher.drain()
        published = [decode_state(p, watcher.swarm, 1) for p in watcher.state_payloads.get(1, [])]
        assert all(s is not None and s.seq <= n_seq for s in published)
    finally:
        watcher.close()
