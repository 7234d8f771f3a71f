"""A pilot over MANUAL_CONTROL (what QGroundControl's virtual joystick sends), over real
loopback UDP with pymavlink: FBWA on ArduPlane, Stabilized on PX4, through two 60 deg
heading changes (right, then back left), then the stick stream stops and the firmware's
RC failsafe acts: ArduPlane CIRCLE after FS_SHORT_TIMEOUT (1.5 s) then RTL after
FS_LONG_TIMEOUT (5 s); PX4 Return after COM_RC_LOSS_T (0.5 s)."""
from __future__ import annotations

import math
import time

import pytest
from pymavlink.dialects.v20 import common as mav
from sitl_support import vehicles

FIXTURES = (vehicles,)
SYSID = 3
T = (SYSID, 1)
pytestmark = pytest.mark.timeout(90)
STICK_HZ = 20.0            # wall clock; at x2 a sample every 0.1 s of simulated time


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class Pilot:
    """Sends the sticks at STICK_HZ while it reads the vehicle's ATTITUDE."""

    def __init__(self, client):
        self.c = client
        self.next_s = 0.0
        self.yaw0 = None
        self.heading = 0.0
        self.alts: list[float] = []

    def fly(self, y: float, until, timeout_s: float = 30.0, x: float = 0.0, z: float = 350.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            now = time.monotonic()
            if now >= self.next_s:
                self.next_s = now + 1.0 / STICK_HZ
                self.c.send(mav.MAVLink_manual_control_message(SYSID, int(x), int(y), int(z), 0, 0))
            for m in self.c.recv(0.01):
                if m.get_type() == "ATTITUDE":
                    yaw = math.degrees(m.yaw)
                    self.yaw0 = yaw if self.yaw0 is None else self.yaw0
                    self.heading = _wrap_deg(yaw - self.yaw0)
                    if until(self, m):
                        return m
                elif m.get_type() == "GLOBAL_POSITION_INT":
                    self.alts.append(m.relative_alt / 1000.0)
        raise AssertionError(f"stick phase not done in {timeout_s} s (heading {self.heading:.1f})")


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_a_pilot_flies_two_60_degree_turns_then_the_rc_failsafe(vehicles, firmware):
    ardu = firmware == "ardupilot"
    v, comp, gcs = vehicles(speedup=2.0, sysid=SYSID, firmware=firmware)
    pilot = Pilot(comp)
    pilot.fly(0, lambda p, m: True)                       # the stream runs first (PX4's rule)
    mode = (1, 5) if ardu else (1, 7)                      # FBWA / Stabilized
    assert comp.command(mav.MAV_CMD_DO_SET_MODE, *mode, target=T).result == mav.MAV_RESULT_ACCEPTED
    limit = 45.0 if ardu else 50.0                         # ROLL_LIMIT_DEG / FW_R_LIM
    # Right stick at 60 %: bank 0.6 x the limit, held until 60 deg of heading change.
    # (The bank is read once the turn is well on: the roll-in's overshoot has died out.)
    m = pilot.fly(600, lambda p, m: p.heading >= 60.0)
    assert math.degrees(m.roll) == pytest.approx(0.6 * limit, abs=2.0)
    # Level, then left until the heading is back where it started.
    pilot.fly(0, lambda p, m: abs(math.degrees(m.roll)) < 2.0)
    m = pilot.fly(-600, lambda p, m: p.heading <= 0.0)
    assert math.degrees(m.roll) == pytest.approx(-0.6 * limit, abs=2.0)
    last = pilot.fly(0, lambda p, m: abs(math.degrees(m.roll)) < 2.0)
    assert abs(pilot.heading) < 8.0                       # the roll-out's overshoot
    assert max(pilot.alts) - min(pilot.alts) < 30.0
    # The sticks stop: the RC failsafe, timed on the vehicle's clock (its ATTITUDE
    # stream at 100 Hz; a mode change sends its HEARTBEAT at once).
    t_stop = last.time_boot_ms / 1000.0

    def at_mode(mode: int) -> float:
        comp.wait("HEARTBEAT", 15.0, cond=lambda m: m.custom_mode == mode)
        return comp.wait("ATTITUDE", 3.0).time_boot_ms / 1000.0 - t_stop

    # The last ATTITUDE read may trail the vehicle's clock when the machine is loaded,
    # so the stop instant is known to a few tenths at worst: the gap between ArduPlane's
    # two failsafes (5 - 1.5 s) is the sharp figure.
    if ardu:
        t_short = at_mode(1)                       # CIRCLE: FS_SHORT_TIMEOUT 1.5 s
        t_long = at_mode(11)                       # RTL: FS_LONG_TIMEOUT 5 s
        assert 1.4 <= t_short <= 2.3
        assert t_long - t_short == pytest.approx(3.5, abs=0.15)
    else:
        assert 0.4 <= at_mode((4 << 16) | (5 << 24)) <= 1.2     # Return: COM_RC_LOSS_T
