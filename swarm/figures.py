"""The paper's figures 3-7 (plus a top view and the minimum separation) as PNG."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: runs write files, they never open windows
import matplotlib.pyplot as plt  # noqa: E402

from swarm.metrics import RunSeries  # noqa: E402

FIGURES = ("fig3_trajectories_3d.png", "fig4_distance.png", "fig5_diff_speed.png",
           "fig6_azimuth.png", "fig7_elevation.png", "top_view.png", "min_separation.png")
_DPI = 110


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)


def _follower_plot(rs: RunSeries, out: Path, name: str, field: str, ylabel: str, title: str,
                   command_field: str | None = None) -> None:
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for f in rs.followers:
        line, = ax.plot(rs.t_s, getattr(f, field),
                        label=f"{rs.names[f.sysid]} (leader {rs.names[f.leader]})")
        if command_field is not None:
            ax.axhline(getattr(f, command_field), color=line.get_color(), ls=":", lw=0.9)
    ax.set_xlabel("time, s")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, out / name)


def write_figures(rs: RunSeries, out: Path, title: str) -> list[Path]:
    out = Path(out)
    fig = plt.figure(figsize=(6.4, 5.0))
    ax = fig.add_subplot(projection="3d")
    for s, p in rs.pos_ned_m.items():
        # North, East, altitude (up), as the paper draws its trajectories.
        ax.plot(p[:, 0], p[:, 1], -p[:, 2], label=rs.names[s])
        ax.scatter(p[-1, 0], p[-1, 1], -p[-1, 2], s=12)
    ax.set_xlabel("north, m")
    ax.set_ylabel("east, m")
    ax.set_zlabel("altitude, m")
    ax.set_title(f"{title}: trajectories (fig. 3)")
    ax.legend(fontsize=8)
    _save(fig, out / FIGURES[0])

    _follower_plot(rs, out, FIGURES[1], "dist_m", "|s_LF|, m",
                   f"{title}: distance to leader (fig. 4)", "d_e_m")
    _follower_plot(rs, out, FIGURES[2], "diff_speed_mps", "|v_LF|, m/s",
                   f"{title}: differential speed (fig. 5)")
    _follower_plot(rs, out, FIGURES[3], "az_deg", "Az, deg",
                   f"{title}: azimuth (fig. 6)", "az_cmd_deg")
    _follower_plot(rs, out, FIGURES[4], "el_deg", "El, deg",
                   f"{title}: elevation (fig. 7)", "el_cmd_deg")

    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    for s, p in rs.pos_ned_m.items():
        ax.plot(p[:, 1], p[:, 0], label=rs.names[s])
        ax.plot(p[-1, 1], p[-1, 0], "o", ms=4, color=ax.lines[-1].get_color())
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east, m")
    ax.set_ylabel("north, m")
    ax.set_title(f"{title}: top view (dots: final positions)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, out / FIGURES[5])

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.plot(rs.t_s, rs.min_separation_m)
    ax.set_xlabel("time, s")
    ax.set_ylabel("closest pair, m")
    ax.set_title(f"{title}: minimum separation between any two vehicles")
    ax.grid(True, alpha=0.3)
    _save(fig, out / FIGURES[6])
    return [out / n for n in FIGURES]
