"""A scenario file for a formation of any size, written out with every key commented
(formation-swarm new NAME --shape v|echelon|line --vehicles N --spacing M).

The shapes, about the main leader B1 (sysid 1) flying north, the paper's azimuth sign
(Az_c > 0: the follower on its leader's left):

- ``v``: two arms, B2, B4, B6... on the left at +az, B3, B5, B7... on the right at -az;
  rank k of an arm k x spacing from B1.
- ``echelon``: one arm, on the right at -az (``--side left``: +az).
- ``line``: line abreast, the arms at +-90 degrees: rank k k x spacing to either side.

Front mode (the default) has each follower follow the one ahead in its arm at the
spacing; leader mode has every follower follow B1 at its composed slot. The same
shape either way. Each follower starts ``start_back_m`` behind and ``start_out_m``
outside its slot (away from B1's track), level at the trajectory's speed, so a run
shows the formation forming; the gains are left to the defaults, which fly any of
these shapes (docs/scenarios.md, "Guidance defaults"). The vehicles know their positions
exactly (``gps = "ideal"``) unless ``gps`` names a receiver class, whose errors then set
the acceptance bounds written.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from companion.guidance import GuidanceParams
from messages.bus import check_swarm_id
from messages.config import ConfigError
from sitl.nav_errors import GNSS_CLASSES

SHAPES = ("v", "echelon", "line")
MODES = ("front", "leader")
FIRMWARES = ("px4", "ardupilot", "mixed")
D_N_DEFAULT_M = GuidanceParams.d_n_m
# The collision radius must stay below the closest two slots (docs/design.md, (19));
# this much below, or the new file sets d_n_m itself.
D_N_MARGIN = 0.75


@dataclass(frozen=True)
class Slot:
    """Follower ``sysid`` at ``d_e_m``, ``az_deg`` of ``leader``; its place relative to
    B1 in B1's frame (forward, right), m; ``side`` +1 left of B1's track, -1 right."""
    sysid: int
    leader: int
    d_e_m: float
    az_deg: float
    forward_m: float
    right_m: float
    side: int


def slots(shape: str, n: int, spacing_m: float, az_deg: float, mode: str,
          side: str = "right") -> list[Slot]:
    """The followers' slots (sysids 2..n) in the order written."""
    if shape not in SHAPES:
        raise ConfigError(f"--shape {shape}: expected one of {', '.join(SHAPES)}")
    if mode not in MODES:
        raise ConfigError(f"--mode {mode}: expected one of {', '.join(MODES)}")
    if not isinstance(n, int) or not 2 <= n <= 250:
        raise ConfigError(f"--vehicles {n}: expected 2 to 250 (sysids 1..N)")
    if not (math.isfinite(spacing_m) and 3.0 <= spacing_m <= 500.0):
        raise ConfigError(f"--spacing {spacing_m}: expected 3 to 500 m")
    if not (math.isfinite(az_deg) and 0.0 < az_deg <= 90.0):
        raise ConfigError(f"--az-deg {az_deg}: expected more than 0 and at most 90 degrees")
    if side not in ("left", "right"):
        raise ConfigError(f"--side {side}: expected left or right")
    az = 90.0 if shape == "line" else az_deg
    out = []
    last_in_arm: dict[int, int] = {}
    rank_in_arm: dict[int, int] = {}
    for sysid in range(2, n + 1):
        if shape == "echelon":
            arm = 1 if side == "left" else -1
        else:
            arm = 1 if sysid % 2 == 0 else -1
        rank = rank_in_arm.get(arm, 0) + 1
        rank_in_arm[arm] = rank
        a = math.radians(arm * az)
        # s_LF = leader - follower = d (cos Az, sin Az) in the leader's (forward, right):
        # the follower sits at -s from its leader, ranks stacking along the arm.
        forward, right = -rank * spacing_m * math.cos(a), -rank * spacing_m * math.sin(a)
        if mode == "front":
            leader, d_e = last_in_arm.get(arm, 1), spacing_m
        else:
            leader, d_e = 1, rank * spacing_m
        last_in_arm[arm] = sysid
        out.append(Slot(sysid, leader, d_e, arm * az, forward, right, arm))
    return out


def closest_slots_m(followers: list[Slot]) -> float:
    pts = [(0.0, 0.0)] + [(s.forward_m, s.right_m) for s in followers]
    return min(math.dist(a, b) for i, a in enumerate(pts) for b in pts[i + 1:])


def _num(x: float) -> str:
    """x to the millimetre, always with a decimal point (a TOML float)."""
    return repr(round(float(x), 3) + 0.0)


def _kv(text: str, comment: str = "") -> str:
    """A line with its comment in the column the bundled scenarios use."""
    return f"{text:<29} # {comment}" if comment else text


def _vec(v) -> str:
    return "[" + ", ".join(f"{x:.3f}" for x in v) + "]"


def scenario_text(name: str, shape: str, n: int, spacing_m: float, *, mode: str = "front",
                  az_deg: float = 20.0, side: str = "right", firmware: str = "px4",
                  speed_mps: float = 15.0, alt_m: float = 100.0, start_back_m: float = 3.0,
                  start_out_m: float = 2.0, duration_s: float = 60.0, gps: str = "ideal") -> str:
    """The TOML text of the scenario (checked by swarm.scenario.file.load in the tests)."""
    try:
        check_swarm_id(name)
    except ValueError:
        raise ConfigError(f"NAME {name!r}: expected 1-32 characters of [A-Za-z0-9_-] "
                          "(it is the swarm id, a key chunk of the bus)") from None
    if firmware not in FIRMWARES:
        raise ConfigError(f"--firmware {firmware}: expected one of {', '.join(FIRMWARES)}")
    if gps not in GNSS_CLASSES:
        raise ConfigError(f"--gps {gps}: expected one of {', '.join(GNSS_CLASSES)}")
    for flag, v, lo, hi in (("--speed", speed_mps, 11.0, 30.0), ("--alt", alt_m, 20.0, 5000.0),
                            ("--start-back", start_back_m, 0.0, 50.0),
                            ("--start-out", start_out_m, 0.0, 50.0),
                            ("--duration", duration_s, 1.0, 86400.0)):
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ConfigError(f"{flag} {v}: expected {lo:g} to {hi:g}")
    followers = slots(shape, n, spacing_m, az_deg, mode, side)
    closest = closest_slots_m(followers)
    d_n = D_N_DEFAULT_M if closest * D_N_MARGIN >= D_N_DEFAULT_M else \
        math.floor(closest * D_N_MARGIN * 10.0) / 10.0
    what = {"v": f"a V, arms at Az +-{_num(az_deg)} deg",
            "echelon": f"an echelon on the {side}, Az {'+' if side == 'left' else '-'}{_num(az_deg)} deg",
            "line": "a line abreast, Az +-90 deg"}[shape]
    mode_text = ("front mode: each follower follows the one ahead in its arm"
                 if mode == "front" else "leader mode: every follower follows B1")
    L = [
        f"# {name}: {n} vehicles in {what}, {_num(spacing_m)} m apart; {mode_text}.",
        f"# Written by formation-swarm new {name} --shape {shape} --vehicles {n} "
        f"--spacing {_num(spacing_m)};",
        "# edit freely: docs/scenarios.md lists every key. Every follower starts "
        f"{_num(start_back_m)} m behind",
        f"# and {_num(start_out_m)} m outside its slot, level, heading north.",
        "",
        "[swarm]",
        _kv(f'id = "{name}"', "the bus's key chunk: 1-32 of [A-Za-z0-9_-]"),
        "",
        _kv("[origin]", "the shared NED origin (PX4 SITL's default home)"),
        "lat_deg = 47.397742",
        "lon_deg = 8.545594",
        _kv("alt_m = 0.0", "AMSL"),
        "",
        "[run]",
        _kv(f"duration_s = {_num(duration_s)}", "formation-swarm run --duration wins"),
        _kv("# rate_hz = 50.0", "guidance rate, a divisor of 200 Hz"),
        "",
        "[formation]",
        _kv(f'mode = "{mode}"', '"front": the leaders named below; "leader": all follow B1'),
        _kv(f"d_e_m = {_num(spacing_m)}", "a follower's distance when it names none"),
        "",
        _kv("[trajectory]", "B1's path: a virtual leader its companion flies"),
        _kv('kind = "straight"', 'or "turn" (turn_rate_deg_s, turn_start_s), "waypoints"'),
        f"speed_mps = {_num(speed_mps)}",
        "",
        _kv("[guidance]", "every key optional: the defaults fly any of these shapes"),
        _kv("# f1_per_s2 = 0.16", "(1) distance adjustment"),
        _kv("# f2_per_s = 0.6", "(3) velocity alignment"),
        _kv("# f3_mps2_per_rad = 1.6", "(13) azimuth, at structure_ref_m"),
        _kv("# f4_mps2_per_rad = 1.6", "(16) elevation, at structure_ref_m"),
        _kv("# structure_ref_m = 10.0", "f3, f4 scale with d_e / this (0: the paper's)"),
        _kv("# leader_weight = 0.5", "front mode: B1's share of the reference (0: the paper's)"),
        _kv("# fs_per_s2 = 1.0", "(19) collision avoidance"),
    ]
    if d_n == D_N_DEFAULT_M:
        L.append(_kv("# d_n_m = 5.0", f"avoidance radius, below the closest slots ({closest:.2f} m)"))
    else:
        L.append(_kv(f"d_n_m = {d_n!r}", f"avoidance radius, below the closest slots "
                                       f"({closest:.2f} m; the default 5 m is not)"))
    L += [
        _kv('# slot_frame = "leader_velocity"', 'the paper\'s (8); "leader_path" holds in turns'),
        "",
        _kv("[navigation]", "what each vehicle knows of its position (docs/sitl.md)"),
        _kv(f'gps = "{gps}"', '"ideal": exact; "rtk"; "standard": a single-frequency receiver'),
        _kv("# seed = 0", "the GNSS errors' random draws"),
        "",
        _kv("# [environment]", "still air unless set"),
        "# wind_speed_mps = 5.0",
        _kv("# wind_from_deg = 90.0", "where it blows from"),
        _kv('# turbulence = "light"', '"none" | "light" | "moderate" | "severe"'),
        "",
        "[companion]",
        _kv('# output = "auto"', '"acceleration" | "attitude" | "auto": what the autopilot flies'),
        _kv("# state_rate_hz = 25.0", "own state on the bus"),
        "",
    ]
    fw_of = {1: "px4" if firmware == "px4" else "ardupilot"}
    for s in followers:
        fw_of[s.sysid] = firmware if firmware != "mixed" else ("px4" if s.sysid % 2 == 0 else "ardupilot")
    down = -alt_m
    velocity = f"vel_body_mps = [{_num(speed_mps)}, 0.0, 0.0]"
    L += ["[[vehicles]]", "sysid = 1", _kv('name = "B1"', "no leader: the main leader"),
          f"pos_ned_m = {_vec((0.0, 0.0, down))}",
          _kv(velocity, "wings level; heading_deg = 0.0 (north)")]
    if fw_of[1] != "px4":
        L.append(_kv(f'firmware = "{fw_of[1]}"', 'SITL personality: "px4" (default) or "ardupilot"'))
    L.append("")
    for s in followers:
        north = s.forward_m - start_back_m
        east = s.right_m - s.side * start_out_m
        L += ["[[vehicles]]", f"sysid = {s.sysid}", f'name = "B{s.sysid}"', f"leader = {s.leader}"]
        if s.d_e_m != spacing_m:
            L.append(f"d_e_m = {_num(s.d_e_m)}")
        first = s.sysid == 2
        L += [_kv(f"az_cmd_deg = {_num(s.az_deg)}", "> 0: on the leader's left" if first else ""),
              _kv("el_cmd_deg = 0.0", "> 0: below the leader" if first else ""),
              f"pos_ned_m = {_vec((north, east, down))}", velocity]
        if fw_of[s.sysid] != "px4":
            L.append(f'firmware = "{fw_of[s.sysid]}"')
        L.append("")
    L.append(_kv("[acceptance]", "formation-swarm run exits 1 when one fails"))
    if gps == "standard":
        # The bounds paper_v5_field was measured to (true positions; docs/sitl.md): the
        # relative error of two standard receivers, not the guidance, sets them.
        L += [_kv("from_s = 40.0", "the steady window: from here to the end"),
              _kv("slot_tol_m = 7.0", "true slot error, as paper_v5_field (docs/sitl.md)"),
              _kv("distance_tol_m = 4.0", "| |s_LF| - d_e |, true positions")]
    else:
        L += [_kv("from_s = 30.0", "the steady window: from here to the end"),
              _kv("distance_tol_m = 0.5", "| |s_LF| - d_e |"),
              "azimuth_tol_deg = 2.0",
              "elevation_tol_deg = 2.0",
              _kv("# slot_tol_m = 0.5", "distance to the slot")]
    L += [_kv("min_separation_m = 2.0", "any two vehicles, the whole run"),
          "# settle_max_s = 30.0",
          ""]
    return "\n".join(L)
