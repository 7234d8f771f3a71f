"""A run folder as run.mcap, for Foxglove (formation-swarm report DIR --mcap).

Written with foxglove-sdk, whose message types are Foxglove's own well-known schemas,
so Foxglove's panels take them as they are:

- ``/vehicle/<name>/fix``: foxglove.LocationFix per vehicle (the Map panel), WGS-84
  from the scenario frame (messages.frames), heading clockwise from north, velocity ENU;
- ``/scene``: foxglove.SceneUpdate (the 3D panel), frame ``enu`` = the scenario's NED
  frame turned to x east, y north, z up: an arrow per aircraft along its velocity, a
  cube per follower's slot (entity ids ``aircraft <name>``, ``slot <name>``);
- ``/formation/errors``: JSON, one message per grid time: each follower's distance,
  azimuth, elevation and slot errors (absolute, as swarm.report.metrics judges them) and the
  minimum separation (the Plot panel).

Everything comes from the tlogs through swarm.report.metrics.series (the report's own 10 Hz
grid, slots and errors), so what Foxglove plots is what metrics.json judged. Message
times (log and publish time, and each message's timestamp) are the run's simulated
UTC: the tlogs' record stamps (swarm.report.logs), so a distributed run lines up with the
wall clock it flew on and a lockstep run with its fixed epoch.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from messages import run_folder
from messages.config import ConfigError
from sitl.fix_kernels import geodetic_rows
from sitl.streams import Geo
from swarm.report.logs import first_stamp_us, read_run
from swarm.scenario import file as scenario_mod

MCAP_FILE = run_folder.MCAP
ERRORS_SCHEMA_NAME = "formation_flight.FormationErrors"
ENU_FRAME = "enu"

_ERRORS_SCHEMA = {
    "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "s since the run's start"},
        "min_separation_m": {"type": "number"},
        "followers": {"type": "object", "additionalProperties": {
            "type": "object", "properties": {k: {"type": "number"} for k in (
                "d_err_m", "az_err_deg", "el_err_deg", "slot_err_m")}}},
    },
}


def _foxglove():
    try:
        import foxglove
        import foxglove.channels
        import foxglove.messages
    except ImportError:
        raise ConfigError("--mcap: the foxglove-sdk package is not installed: "
                          "pip install 'formation-flight[foxglove]'") from None
    return foxglove


def enu(ned: np.ndarray) -> np.ndarray:
    """NED rows as ENU rows (x east, y north, z up)."""
    ned = np.asarray(ned, float)
    return np.column_stack([ned[:, 1], ned[:, 0], -ned[:, 2]])


def yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a turn of yaw_rad about ENU's z (up), from x (east) toward y."""
    return 0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0)


def write_mcap(run_dir: Path, out: Path | None = None) -> Path:
    """Write ``run_dir``/run.mcap (or ``out``) from the folder's tlogs; its path."""
    from swarm.report.metrics import _errors, series
    from swarm.report.run_report import SCENARIO_COPY
    from swarm.scenario.overrides import Overrides
    fg = _foxglove()
    m, ch = fg.messages, fg.channels
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / MCAP_FILE
    sc = scenario_mod.load(run_dir / SCENARIO_COPY,
                           overrides=Overrides.read(run_dir))   # run --set/--seed
    sysids = [s for s in sc.sysids if (run_dir / f"vehicle_{s}.tlog").is_file()]
    if not sysids:
        raise RuntimeError(f"{run_dir}: no vehicle_<sysid>.tlog to write an MCAP from")
    tracks = read_run(run_dir, sysids, sc.companion.origin)
    starts = [u for s in sysids if (u := first_stamp_us(run_dir / f"vehicle_{s}.tlog")) is not None]
    start_ns = min(starts) * 1000
    rs = series(sc, tracks)
    o = sc.companion.origin
    names = rs.names
    ctx = fg.Context()
    if out.exists():
        out.unlink()
    writer = fg.open_mcap(out, context=ctx)
    try:
        fixes = {s: ch.LocationFixChannel(f"/vehicle/{names[s]}/fix", context=ctx) for s in sysids}
        scene = ch.SceneUpdateChannel("/scene", context=ctx)
        errors = fg.Channel("/formation/errors", message_encoding="json", context=ctx,
                            schema=fg.Schema(name=ERRORS_SCHEMA_NAME, encoding="jsonschema",
                                             data=json.dumps(_ERRORS_SCHEMA).encode()))
        here = Geo(o.lat_deg, o.lon_deg, o.alt_m)
        geo = {s: geodetic_rows(rs.pos_ned_m[s], np.zeros_like(rs.pos_ned_m[s]), here)[:3]
               for s in sysids}
        vel = {s: tracks[s].at(rs.t_s)[1] for s in sysids}
        errs = {f.sysid: _errors(f) for f in rs.followers}
        d_n = sc.companion.params.d_n_m
        for k, t in enumerate(rs.t_s.tolist()):
            ns = start_ns + int(round(t * 1e9))
            stamp = m.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)
            entities = []
            for s in sysids:
                lat, lon, alt = (float(geo[s][i][k]) for i in range(3))
                vn, ve, vd = (float(x) for x in vel[s][k])
                fixes[s].log(m.LocationFix(
                    timestamp=stamp, frame_id=names[s], latitude=lat, longitude=lon,
                    altitude=alt, heading=math.atan2(ve, vn) % (2 * math.pi),
                    velocity=m.Vector3(x=ve, y=vn, z=-vd)), log_time=ns)
                p = enu(rs.pos_ned_m[s][k:k + 1])[0]
                q = yaw_quaternion(math.atan2(vn, ve))
                entities.append(m.SceneEntity(
                    timestamp=stamp, frame_id=ENU_FRAME, id=f"aircraft {names[s]}",
                    arrows=[m.ArrowPrimitive(
                        pose=m.Pose(position=m.Vector3(x=p[0], y=p[1], z=p[2]),
                                    orientation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])),
                        shaft_length=1.5, shaft_diameter=0.3, head_length=0.8, head_diameter=0.8,
                        color=m.Color(r=0.10, g=0.60, b=0.31, a=1.0))],
                    spheres=[m.SpherePrimitive(
                        pose=m.Pose(position=m.Vector3(x=p[0], y=p[1], z=p[2]),
                                    orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                        size=m.Vector3(x=2 * d_n, y=2 * d_n, z=2 * d_n),
                        color=m.Color(r=0.6, g=0.6, b=0.6, a=0.15))],
                    texts=[m.TextPrimitive(
                        pose=m.Pose(position=m.Vector3(x=p[0], y=p[1], z=p[2] + 2.0),
                                    orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                        billboard=True, font_size=14.0, scale_invariant=True, text=names[s],
                        color=m.Color(r=0.0, g=0.0, b=0.0, a=1.0))]))
            row: dict = {"t_s": round(t, 3), "followers": {}}
            if math.isfinite(rs.min_separation_m[k]):
                row["min_separation_m"] = float(rs.min_separation_m[k])
            for f in rs.followers:
                if not f.valid[k]:
                    continue
                sp = enu(f.slot_ned_m[k:k + 1])[0]
                entities.append(m.SceneEntity(
                    timestamp=stamp, frame_id=ENU_FRAME, id=f"slot {names[f.sysid]}",
                    cubes=[m.CubePrimitive(
                        pose=m.Pose(position=m.Vector3(x=sp[0], y=sp[1], z=sp[2]),
                                    orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                        size=m.Vector3(x=1.0, y=1.0, z=1.0),
                        color=m.Color(r=0.77, g=0.11, b=0.49, a=0.6))]))
                e_d, e_az, e_el = (float(x[k]) for x in errs[f.sysid])
                row["followers"][names[f.sysid]] = {
                    "d_err_m": e_d, "az_err_deg": e_az, "el_err_deg": e_el,
                    "slot_err_m": float(f.slot_err_m[k])}
            scene.log(m.SceneUpdate(entities=entities), log_time=ns)
            errors.log(row, log_time=ns)
    finally:
        writer.close()
    return out
