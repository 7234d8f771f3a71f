"""The figures of a run, by name, and where they are drawn.

swarm.plots draws them (matplotlib). Here they are handed to two painters from the fork
server (swarm.children), one share each (swarm.plots.SHARES, about equal drawing time),
so a run's figures take half the time on two cores and the launcher itself never
imports matplotlib. A painter that fails or hangs has its share drawn here instead.
"""
from __future__ import annotations

from pathlib import Path

from swarm import children
from swarm.metrics import RunSeries

FIGURES = ("fig3_trajectories_3d.png", "fig4_distance.png", "fig5_diff_speed.png",
           "fig6_azimuth.png", "fig7_elevation.png", "top_view.png", "min_separation.png",
           "slot_error.png", "shape_over_time.png")
N_SHARES = 2
PAINTER_TIMEOUT_S = 120.0


def _paint(k: int, rs: RunSeries, out: Path, title: str) -> None:
    from swarm.plots import draw_share  # imported by the fork server already
    draw_share(k, rs, out, title)


def write_figures(rs: RunSeries, out: Path, title: str) -> list[Path]:
    out = Path(out)
    ctx = children.context()
    if ctx is None:
        for k in range(N_SHARES):
            _paint(k, rs, out, title)
        return [out / n for n in FIGURES]
    painters = [ctx.Process(target=_paint, args=(k, rs, out, title), daemon=True)
                for k in range(N_SHARES)]
    for p in painters:
        p.start()
    for k, p in enumerate(painters):
        p.join(timeout=PAINTER_TIMEOUT_S)
        if p.exitcode != 0:
            if p.is_alive():
                p.kill()
            _paint(k, rs, out, title)
    return [out / n for n in FIGURES]
