"""One vehicle's geofence watch, as ArduPlane's fence_check (AC_Fence) and PX4's navigator
geofence check and commander failsafe run it (docs/sitl.md, "Geofence and rally";
docs/references.md, "Geofence and rally").

``step(now_s, pos_ned, alt_amsl, armed, custom_mode)`` runs at CHECK_RATE_HZ (the
caller keeps ``next_s``), returns the action a new breach calls for, or None, and queues
what the vehicle says (``outbox``: STATUSTEXT, ArduPlane's FENCE_STATUS). With no fence
loaded (PX4) or none enabled (ArduPlane) a step is a version check and a few parameter
reads. No sockets or clocks.

ArduPlane
- Checked while FENCE_ENABLE (or MAV_CMD_DO_FENCE_ENABLE 1, which is not stored in the
  parameter) and a FENCE_TYPE fence present: max altitude above home (bit 1), the circle
  of FENCE_RADIUS about home (2), the uploaded polygons and circles (4).
- A new breach says "<Polygon> fence breached" and, armed and not already recovering
  from one, FENCE_ACTION: 1 (and 8, no landing here) RTL to the best rally point or
  home; 6 and 7 GUIDED to the fence's return point (or, FENCE_RET_RALLY, the rally point)
  at FENCE_RET_ALT, else half way between FENCE_ALT_MIN and FENCE_ALT_MAX above home;
  0 reports only. The recovery lasts until the mode is changed. "Fence breach cleared"
  once back inside. FENCE_STATUS at 1 Hz while enabled, and at once on a breach.
- SYS_STATUS's MAV_SYS_STATUS_GEOFENCE: present with a fence, enabled when also enabled
  with an action, healthy unless breached (AC_Fence::sys_status_*).
PX4
- Checked while GF_ACTION is not 0 and a fence is loaded or GF_MAX_HOR_DIST /
  GF_MAX_VER_DIST set. A zone that does not contain home, or (flying, as these vehicles
  always are) the vehicle, is dropped when the fence loads, with PX4's text.
- A breach (a transition into violation) while armed: 1 no mode change (PX4 only sends
  an event), 2 Hold, 3 Return, with "Failsafe activated". SYS_STATUS unchanged.
Not modelled: ArduPlane's min-altitude fence, backup fences, FENCE_MARGIN notices,
FENCE_OPTIONS; PX4's predicted breach (GF_PREDICT) and its Hold loiter point inside the
fence (the vehicle holds where it is), GF_ACTION 4 and 5 (refused as parameter values),
COM_FAIL_ACT_T's delay, and commander keeping its action while the breach lasts (here
any mode change ends it, as a user takeover would).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from messages import mission as mi
from sitl import geofence
from sitl.params import ARDUPLANE_FENCE_PARAMS, PX4_FENCE_PARAMS

CHECK_RATE_HZ = {"ardupilot": 10.0, "px4": 5.0}   # Plane's fence_check; PX4's 200 ms
STATUS_INTERVAL_S = 1.0
OUTBOX_MAX = 64
ACTION_RTL, ACTION_GUIDED, ACTION_HOLD = "rtl", "guided", "hold"
_GEOFENCE = mav.MAV_SYS_STATUS_GEOFENCE
_NO_FENCE_BITS = (0, 0, _GEOFENCE)        # not present, not enabled, not failed


@dataclass(frozen=True)
class Action:
    kind: str                                 # ACTION_RTL, ACTION_GUIDED or ACTION_HOLD
    point_ne: tuple[float, float] | None = None
    alt_amsl_m: float | None = None


class FenceMonitor:
    """``protocol``: the vehicle's sitl.mission_protocol.MissionProtocol (its fence and
    rally lists); ``params``: firmware parameter name -> value (ParamTable.nav);
    ``item_ne(item)`` / ``home_ne`` / ``home_alt_m``: the navigator's frame."""

    def __init__(self, firmware: str, protocol, params: dict, item_ne, home_ne,
                 home_alt_m: float, rtl_destination=None):
        self.ardupilot = firmware == "ardupilot"
        self.protocol, self.params, self.item_ne = protocol, params, item_ne
        self.home_ne, self.home_alt_m = (float(home_ne[0]), float(home_ne[1])), float(home_alt_m)
        self.rtl_destination = rtl_destination
        self.interval_s = 1.0 / CHECK_RATE_HZ[firmware]
        self.next_s = 0.0
        self.outbox: list = []
        self.boot_offset_s = 0.0
        self.fence = geofence.Fence()
        self._version = -1
        self._pending_load = False
        self.breaches = 0                     # ArduPlane: AC_Fence type bits breached now
        self.violated = False                 # PX4
        self.breach_count = 0
        self.breach_time_ms = 0
        self._status_due_s = 0.0
        self.enabled = bool(self.p("FENCE_ENABLE")) if self.ardupilot else True
        self._param_enabled = self.enabled
        self._recovery_mode: int | None = None   # the mode a breach action entered

    def p(self, name: str) -> float:
        spec = ARDUPLANE_FENCE_PARAMS if self.ardupilot else PX4_FENCE_PARAMS
        return float(self.params.get(name, spec[name][0]))

    # -- what the rest of the vehicle reads ----------------------------------------------
    def present_mask(self) -> int:
        """AC_Fence::present: the configured fence types there is something of."""
        mask = geofence.TYPE_ALT_MAX | geofence.TYPE_CIRCLE
        if self.fence.zones:
            mask |= geofence.TYPE_POLYGON
        return int(self.p("FENCE_TYPE")) & mask

    def sys_status_bits(self) -> tuple[int, int, int]:
        """SYS_STATUS's (present, enabled, health) MAV_SYS_STATUS_GEOFENCE bits."""
        if not self.ardupilot:
            return _NO_FENCE_BITS
        self._refresh()                 # an upload may have come since the last check
        if not self.present_mask():
            return _NO_FENCE_BITS
        self._sync_enabled()
        enabled = self.enabled and int(self.p("FENCE_ACTION")) != 0
        return (_GEOFENCE, _GEOFENCE if enabled else 0, 0 if self.breaches else _GEOFENCE)

    def enable(self, param1: float) -> int:
        """MAV_CMD_DO_FENCE_ENABLE (ArduPilot): param1 0 off, 1 on, 2 the min-altitude
        fence off (not modelled: nothing to do); others FAILED. The MAV_RESULT."""
        if param1 == 2.0:
            return mav.MAV_RESULT_ACCEPTED
        if param1 not in (0.0, 1.0):
            return mav.MAV_RESULT_FAILED
        self.enabled = param1 == 1.0
        if not self.enabled:
            self.breaches = 0
        return mav.MAV_RESULT_ACCEPTED

    # -- the check --------------------------------------------------------------------------
    def idle(self, now_s: float) -> bool:
        """Nothing to check (no fence loaded, none enabled: the usual case), found with a
        few reads; the next check is then due an interval on."""
        if self.protocol.list_version[mi.MISSION_TYPE_FENCE] != self._version:
            return False
        get = self.params.get
        if self.ardupilot:
            quiet = not (self.enabled or self._param_enabled or get("FENCE_ENABLE", 0.0))
        else:
            quiet = not (self.fence.zones or get("GF_MAX_HOR_DIST", 0.0)
                         or get("GF_MAX_VER_DIST", 0.0))
            if quiet:
                self.violated = False
        if quiet:
            self.next_s = now_s + self.interval_s - 1e-9
        return quiet

    def step(self, now_s: float, pos_ned, alt_amsl: float, armed: bool,
             custom_mode: int) -> Action | None:
        self.next_s = now_s + self.interval_s - 1e-9
        self._refresh()
        n, e = float(pos_ned[0]), float(pos_ned[1])
        if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(alt_amsl)):
            return None                   # no position: no breach (both firmwares)
        if self._recovery_mode is not None and custom_mode != self._recovery_mode:
            self._recovery_mode = None    # the mode was changed: the recovery is over
        if self.ardupilot:
            return self._arduplane(now_s, n, e, alt_amsl, armed)
        return self._px4(n, e, alt_amsl, armed)

    def _refresh(self) -> None:
        """The zones of the fence list as stored now."""
        version = self.protocol.list_version[mi.MISSION_TYPE_FENCE]
        if version != self._version:
            self._version = version
            self.fence = geofence.fence_from_items(self.protocol.fence, self.item_ne)
            self._pending_load = not self.ardupilot and self.fence.zones > 0

    def recovering(self, custom_mode: int) -> None:
        """The action has been taken: the vehicle is now in ``custom_mode``."""
        self._recovery_mode = custom_mode

    def _say(self, msg) -> None:
        # Nobody may drain it (a lockstep run): the newest OUTBOX_MAX are kept.
        self.outbox.append(msg)
        del self.outbox[:-OUTBOX_MAX]

    def _text(self, text: str, severity: int) -> None:
        self._say(mav.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _fence_status(self, now_s: float):
        kind = mav.FENCE_BREACH_NONE
        if self.breaches & geofence.TYPE_ALT_MIN:
            kind = mav.FENCE_BREACH_MINALT
        if self.breaches & geofence.TYPE_ALT_MAX:
            kind = mav.FENCE_BREACH_MAXALT
        if self.breaches & (geofence.TYPE_CIRCLE | geofence.TYPE_POLYGON):
            kind = mav.FENCE_BREACH_BOUNDARY
        self._status_due_s = now_s + STATUS_INTERVAL_S
        self._say(mav.MAVLink_fence_status_message(
            int(self.breaches != 0), min(self.breach_count, 65535), kind,
            self.breach_time_ms & 0xFFFFFFFF, mav.FENCE_MITIGATE_UNKNOWN))

    def _sync_enabled(self) -> None:
        on = bool(self.p("FENCE_ENABLE"))
        if on != self._param_enabled:             # AC_Fence::update: a PARAM_SET rules
            self._param_enabled = self.enabled = on

    def _arduplane(self, now_s, n, e, alt_amsl, armed) -> Action | None:
        self._sync_enabled()
        present = self.present_mask()
        if not (self.enabled and present):
            self.breaches = 0
            return None
        now_breached = 0
        if present & geofence.TYPE_ALT_MAX and alt_amsl - self.home_alt_m >= self.p("FENCE_ALT_MAX"):
            now_breached |= geofence.TYPE_ALT_MAX
        if present & geofence.TYPE_CIRCLE and math.hypot(
                n - self.home_ne[0], e - self.home_ne[1]) >= self.p("FENCE_RADIUS"):
            now_breached |= geofence.TYPE_CIRCLE
        if present & geofence.TYPE_POLYGON and geofence.zones_breached(self.fence, n, e):
            now_breached |= geofence.TYPE_POLYGON
        orig, new = self.breaches, now_breached & ~self.breaches
        self.breaches = now_breached
        if new:
            if not orig:
                self.breach_time_ms = int(round((now_s + self.boot_offset_s) * 1000))
            self.breach_count += bin(new).count("1")
            self._fence_status(now_s)
        elif now_s >= self._status_due_s:
            self._fence_status(now_s)
        if not armed or self._recovery_mode is not None:
            return None
        if new:
            self._text(f"{geofence.fence_names(new)} breached", mav.MAV_SEVERITY_NOTICE)
            return self._arduplane_action(n, e, alt_amsl)
        if orig and not now_breached:
            self._text("Fence breach cleared", mav.MAV_SEVERITY_NOTICE)
        return None

    def _arduplane_action(self, n, e, alt_amsl) -> Action | None:
        act = int(self.p("FENCE_ACTION"))
        if act in (1, 8):                 # RTL; AUTOLAND is RTL without a landing model
            return Action(ACTION_RTL)
        if act not in (6, 7):
            return None
        if self.p("FENCE_RET_RALLY") and self.rtl_destination is not None:
            point, alt = self.rtl_destination((n, e), alt_amsl)
            return Action(ACTION_GUIDED, point, alt)
        if self.p("FENCE_RET_ALT") > 0:
            above = self.p("FENCE_RET_ALT")
        else:
            # AC_Fence's safe band, FENCE_MARGIN inside each limit; its middle.
            lo = self.p("FENCE_ALT_MIN") + self.p("FENCE_MARGIN")
            hi = self.p("FENCE_ALT_MAX") - self.p("FENCE_MARGIN")
            above = (lo + hi) / 2.0 if lo < hi else float(self.params.get("RTL_ALTITUDE", 100.0))
        return Action(ACTION_GUIDED, geofence.return_point(self.fence, self.home_ne),
                      self.home_alt_m + above)

    def _px4(self, n, e, alt_amsl, armed) -> Action | None:
        act = int(self.p("GF_ACTION"))
        if self._pending_load:
            self._pending_load = False
            self._px4_load(n, e, act)
        hor, ver = self.p("GF_MAX_HOR_DIST"), self.p("GF_MAX_VER_DIST")
        if act == 0 or not (self.fence.zones or hor > 0 or ver > 0):
            self.violated = False
            return None
        violated = ((hor > 0 and math.hypot(n - self.home_ne[0], e - self.home_ne[1]) >= hor)
                    or (ver > 0 and alt_amsl - self.home_alt_m >= ver)
                    or geofence.zones_breached(self.fence, n, e))
        new = violated and not self.violated
        self.violated = violated
        if not (new and armed) or act == 1 or self._recovery_mode is not None:
            return None
        self._text("Failsafe activated", mav.MAV_SEVERITY_CRITICAL)
        return Action(ACTION_HOLD if act == 2 else ACTION_RTL)

    def _px4_load(self, n, e, act: int) -> None:
        """Geofence::_updateFence: each zone must contain home, and (a fence with an
        action, the vehicle flying) the vehicle too; one that does not is dropped."""
        f = self.fence
        polygons = tuple(p for p in f.polygons
                         if self._px4_keeps(geofence.Fence(polygons=(p,)), n, e, act))
        circles = tuple(c for c in f.circles
                        if self._px4_keeps(geofence.Fence(circles=(c,)), n, e, act))
        self.fence = geofence.Fence(polygons, circles, f.return_point_ne)

    def _px4_keeps(self, one: geofence.Fence, n: float, e: float, act: int) -> bool:
        if geofence.zones_breached(one, *self.home_ne):
            self._text("Geofence invalid, doesn't contain Home position", mav.MAV_SEVERITY_CRITICAL)
            return False
        if act != 0 and geofence.zones_breached(one, n, e):
            self._text("Geofence invalid, doesn't contain current vehicle position",
                       mav.MAV_SEVERITY_CRITICAL)
            return False
        return True
