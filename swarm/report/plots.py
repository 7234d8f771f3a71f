"""The figures' drawing (matplotlib): the paper's figures 3-7, a top view, the minimum
separation, the slot error and the shape over time, as PNG (swarm.report.figures names them)."""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")  # headless: runs write files, they never open windows
import matplotlib.pyplot as plt  # noqa: E402 - after use("Agg"), before any figure
from matplotlib.collections import LineCollection  # noqa: E402 - after use("Agg")
from mpl_toolkits.mplot3d.art3d import Line3DCollection  # noqa: E402 - after use("Agg")

from messages.run_folder import FIGURES  # noqa: E402 - after use("Agg")
from swarm.report.metrics import RunSeries  # noqa: E402 - imports pyplot's users after the backend is set

_DPI = 110
# zlib's level for the PNGs: at 3 a figure is about a tenth larger than at Pillow's
# default 6 and is written in a third of the time (a tenth of the figures' drawing).
_PNG_COMPRESS_LEVEL = 3
# Titles at the top of their axes (plus axes.titlepad), not placed by measuring every
# tick label of the top axis to clear it (none of these axes has top tick labels): that
# measuring was a sixth of the figures' drawing time. The 3-D axes keep the automatic
# placement (their top is inside the drawing).
plt.rcParams["axes.titley"] = 1.0


SNAPSHOT_S = 10.0
# Above this many lines a figure draws them as one collection without a legend: a
# 101-vehicle V's hundred legend entries (and matplotlib's search for the best place to
# put them) took most of its figures' 11 s, and cannot be read anyway.
MANY_LINES = 12


# Each figure's margins, fixed for its size and layout rather than found by
# tight_layout, which measured every label and was half of a time series' cost and a
# third of the others'.
_SINGLE_AXES = {"left": 0.11, "right": 0.98, "bottom": 0.13, "top": 0.92}   # 6.4 x 3.8 in
_TRAJECTORIES = {"left": 0.02, "right": 0.95, "bottom": 0.04, "top": 0.95}  # 6.4 x 5.0, 3-D
_TOP_VIEW = {"left": 0.07, "right": 0.99, "bottom": 0.11, "top": 0.87, "wspace": 0.25}
_SHAPES = {"left": 0.09, "right": 0.99, "bottom": 0.1, "top": 0.86, "wspace": 0.08,
           "hspace": 0.25}


def _save(fig, path: Path, margins: dict) -> None:
    fig.subplots_adjust(**margins)
    fig.savefig(path, dpi=_DPI, pil_kwargs={"compress_level": _PNG_COMPRESS_LEVEL})
    plt.close(fig)


def _cycle_colours(n: int) -> list:
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return [cycle[k % len(cycle)] for k in range(n)]


def _many_follower_plot(ax, rs: RunSeries, field: str, command_field: str | None) -> None:
    """Every follower's series as one LineCollection (in the colour cycle), the slots in
    force as a second, dotted one; the title says how many."""
    colours = _cycle_colours(len(rs.followers))
    t = np.asarray(rs.t_s, float)
    ax.add_collection(LineCollection(
        [np.column_stack([t, getattr(f, field)]) for f in rs.followers], colors=colours, lw=0.8))
    if command_field is not None:
        ax.add_collection(LineCollection(
            [np.column_stack([t, getattr(f, command_field)]) for f in rs.followers],
            colors=colours, linestyles=":", lw=0.7))
    ax.autoscale_view()
    ax.text(0.99, 0.97, f"{len(rs.followers)} followers", transform=ax.transAxes,
            ha="right", va="top", fontsize=8)


def _follower_plot(rs: RunSeries, out: Path, name: str, field: str, ylabel: str, title: str,
                   command_field: str | None = None) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    if len(rs.followers) > MANY_LINES:
        _many_follower_plot(ax, rs, field, command_field)
        ax.set_xlabel("time, s")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        _save(fig, out / name, _SINGLE_AXES)
        return
    for f in rs.followers:
        line, = ax.plot(rs.t_s, getattr(f, field),
                        label=f"{rs.names[f.sysid]} (leader {rs.names[f.leader]})")
        if command_field is not None:   # the slot in force (it changes when a leader goes)
            ax.plot(rs.t_s, getattr(f, command_field), color=line.get_color(), ls=":", lw=0.9)
    ax.set_xlabel("time, s")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, out / name, _SINGLE_AXES)


def _trajectories_3d(rs: RunSeries, out: Path, title: str) -> None:
    with plt.rc_context({"axes.titley": None}):      # placed as matplotlib places it
        _trajectories_3d_drawn(rs, out, title)


def _trajectories_3d_drawn(rs: RunSeries, out: Path, title: str) -> None:
    fig = plt.figure(figsize=(6.4, 5.0))
    ax = fig.add_subplot(projection="3d")
    if len(rs.pos_ned_m) > MANY_LINES:
        tracks = [p * (1.0, 1.0, -1.0) for p in rs.pos_ned_m.values()]
        colours = _cycle_colours(len(tracks))
        ax.add_collection3d(Line3DCollection(tracks, colors=colours, lw=0.6))
        ends = np.array([p[-1] for p in tracks])
        ax.scatter(ends[:, 0], ends[:, 1], ends[:, 2], s=6, c=colours)
        lo, hi = np.min([p.min(axis=0) for p in tracks], 0), np.max([p.max(axis=0) for p in tracks], 0)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2] - 1.0, hi[2] + 1.0)
    else:
        for s, p in rs.pos_ned_m.items():
            # North, East, altitude (up), as the paper draws its trajectories.
            ax.plot(p[:, 0], p[:, 1], -p[:, 2], label=rs.names[s])
            ax.scatter(p[-1, 0], p[-1, 1], -p[-1, 2], s=12)
        ax.legend(fontsize=8)
    ax.set_xlabel("north, m")
    ax.set_ylabel("east, m")
    ax.set_zlabel("altitude, m")
    ax.set_title(f"{title}: trajectories (fig. 3)")
    _save(fig, out / FIGURES[0], _TRAJECTORIES)


def _min_separation(rs: RunSeries, out: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(rs.t_s, rs.min_separation_m)
    ax.set_xlabel("time, s")
    ax.set_ylabel("closest pair, m")
    ax.set_title(f"{title}: minimum separation between any two vehicles")
    ax.grid(True, alpha=0.3)
    _save(fig, out / FIGURES[6], _SINGLE_AXES)


def _distance(rs: RunSeries, out: Path, title: str) -> None:
    _follower_plot(rs, out, FIGURES[1], "dist_m", "|s_LF|, m",
                   f"{title}: distance to leader (fig. 4)", "d_e_t")


def _speed(rs: RunSeries, out: Path, title: str) -> None:
    _follower_plot(rs, out, FIGURES[2], "diff_speed_mps", "|v_LF|, m/s",
                   f"{title}: differential speed (fig. 5)")


def _azimuth_elevation(rs: RunSeries, out: Path, title: str) -> None:
    _follower_plot(rs, out, FIGURES[3], "az_deg", "Az, deg",
                   f"{title}: azimuth (fig. 6)", "az_cmd_t_deg")
    _follower_plot(rs, out, FIGURES[4], "el_deg", "El, deg",
                   f"{title}: elevation (fig. 7)", "el_cmd_t_deg")


def _slot_error(rs: RunSeries, out: Path, title: str) -> None:
    _follower_plot(rs, out, FIGURES[7], "slot_err_m", "distance to slot, m",
                   f"{title}: slot error (slot frame of the scenario)")


def _top_view(rs: RunSeries, out: Path, title: str) -> None:
    """Ground tracks, and the shape at the end: every vehicle relative to the main
    leader in its heading frame, each follower linked to its leader."""
    fig, (track, shape) = plt.subplots(1, 2, figsize=(9.6, 4.6),
                                       gridspec_kw={"width_ratios": [1, 1.2]})
    many = len(rs.pos_ned_m) > MANY_LINES
    if many:
        colours = _cycle_colours(len(rs.pos_ned_m))
        track.add_collection(LineCollection([p[:, 1::-1] for p in rs.pos_ned_m.values()],
                                            colors=colours, lw=0.6))
        ends = np.array([p[-1] for p in rs.pos_ned_m.values()])
        track.scatter(ends[:, 1], ends[:, 0], s=4, c=colours)
        track.autoscale_view()
    else:
        for s, p in rs.pos_ned_m.items():
            track.plot(p[:, 1], p[:, 0], label=rs.names[s], lw=0.8)
            track.plot(p[-1, 1], p[-1, 0], "o", ms=3, color=track.lines[-1].get_color())
    track.set_xlabel("east, m")
    track.set_ylabel("north, m")
    track.set_title("ground tracks (dots: end)")
    track.grid(True, alpha=0.3)
    if not many:
        track.legend(fontsize=7)

    # The graph in force at the end: after a departure its followers' new leaders, and
    # the departed vehicle left out of the shape.
    followers = {f.sysid: (f.leader if f.leader_t is None else int(f.leader_t[-1]))
                 for f in rs.followers}
    gone = {s for s, lead in followers.items() if lead < 0}
    followers = {s: lead for s, lead in followers.items() if s not in gone}
    main = next(s for s in rs.pos_ned_m if s not in followers and s not in gone)
    p_main = rs.pos_ned_m[main]
    heading = np.arctan2(p_main[-1, 1] - p_main[-11, 1], p_main[-1, 0] - p_main[-11, 0])
    c, s_ = np.cos(heading), np.sin(heading)

    def rel(sysid):  # (right, forward) of the main leader at the end, m
        dn, de = rs.pos_ned_m[sysid][-1, :2] - p_main[-1, :2]
        return -s_ * dn + c * de, c * dn + s_ * de

    if many:   # one collection of links, one scatter of vehicles, no names
        shape.add_collection(LineCollection([(rel(f), rel(leader)) for f, leader in followers.items()],
                                            colors="0.6", lw=0.8, zorder=1))
        shown = [k for k, sysid in enumerate(rs.pos_ned_m) if sysid not in gone]
        xy = np.array([rel(sysid) for sysid in rs.pos_ned_m if sysid not in gone])
        shape.scatter(xy[:, 0], xy[:, 1], s=14, marker="^", c=[colours[k] for k in shown], zorder=2)
        shape.autoscale_view()
    else:
        for f, leader in followers.items():
            (x0, y0), (x1, y1) = rel(f), rel(leader)
            shape.plot([x0, x1], [y0, y1], color="0.6", lw=1, zorder=1)
    for k, sysid in enumerate(rs.pos_ned_m):
        if many or sysid in gone:
            continue
        x, y = rel(sysid)
        shape.plot(x, y, "^", ms=9, color=f"C{k}", zorder=2)
        shape.annotate(rs.names[sysid], (x, y), textcoords="offset points", xytext=(6, -3),
                       fontsize=8)
    shape.set_aspect("equal", adjustable="datalim")
    shape.set_xlabel("right of the main leader, m")
    shape.set_ylabel("ahead of the main leader, m")
    left = f"; left: {', '.join(rs.names[s] for s in sorted(gone))}" if gone else ""
    shape.set_title(f"shape at t = {rs.t_s[-1]:.0f} s (lines: follower to leader{left})")
    shape.grid(True, alpha=0.3)
    fig.suptitle(f"{title}: top view")
    _save(fig, out / FIGURES[5], _TOP_VIEW)


def _shape_over_time(rs: RunSeries, out: Path, title: str) -> None:
    """The shape every SNAPSHOT_S in the main leader's heading frame: each vehicle (a
    triangle) and its slot (a ring, in the scenario's slot frame), so a person sees at a
    glance whether a turning formation held."""
    step = max(1, int(round(SNAPSHOT_S / (rs.t_s[1] - rs.t_s[0])))) if len(rs.t_s) > 1 else 1
    ks = list(range(0, len(rs.t_s), step))[1:] or [len(rs.t_s) - 1]
    # At most 5 a row, the rows as full as they can be: six snapshots are 3 x 2, not a
    # row of five and one alone beside four empty panels.
    rows = -(-len(ks) // 5)
    cols = -(-len(ks) // rows)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.9 * rows), squeeze=False,
                             sharex=True, sharey=True)
    main = next(s for s in rs.pos_ned_m if s not in {f.sysid for f in rs.followers})
    p_main = rs.pos_ned_m[main]
    for ax, k in zip(axes.flat, ks):
        j = max(k - 1, 0)
        heading = np.arctan2(p_main[k, 1] - p_main[j, 1], p_main[k, 0] - p_main[j, 0])
        c, s_ = np.cos(heading), np.sin(heading)

        def rel(p):  # (right, ahead) of the main leader at time k, m
            dn, de = p[:2] - p_main[k, :2]
            return -s_ * dn + c * de, c * dn + s_ * de

        ax.plot(0.0, 0.0, "^", ms=6, color="C0")
        shown = [f for f in rs.followers if f.leader_t[k] >= 0]
        if shown:   # one artist for the slots, one for the vehicles: 101 x 2 took seconds
            slots = np.array([rel(f.slot_ned_m[k]) for f in shown])
            here = np.array([rel(rs.pos_ned_m[f.sysid][k]) for f in shown])
            ax.plot(slots[:, 0], slots[:, 1], "o", ms=7, mfc="none", color="0.5", ls="none")
            ax.plot(here[:, 0], here[:, 1], "^", ms=5, color="C1", ls="none")
        ax.set_title(f"t = {rs.t_s[k]:.0f} s", fontsize=9)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(ks):]:
        ax.axis("off")
    fig.supxlabel("right of the main leader, m")
    fig.supylabel("ahead, m")
    fig.suptitle(f"{title}: vehicles (triangles) and their slots (rings) every {SNAPSHOT_S:g} s")
    _save(fig, out / FIGURES[8], _SHAPES)


# The figures in two shares of about equal drawing time, one a core (paper_v5, CPU
# seconds, medians of five: the shape over time 0.19, the azimuth and elevation pair
# 0.17, the top view 0.16, the 3-D tracks 0.14, the other time series 0.06-0.09; 0.50
# and 0.48 in all).
SHARES = ((_shape_over_time, _distance, _speed, _slot_error, _min_separation),
          (_trajectories_3d, _top_view, _azimuth_elevation))


def draw_share(k: int, rs: RunSeries, out: Path, title: str) -> None:
    for draw in SHARES[k]:
        draw(rs, Path(out), title)
