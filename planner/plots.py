"""The run's pictures (matplotlib's object API, rendered by Agg; no display needed).

* ``top_view.png`` -- like the paper's Fig. 6: shaded terrain with contours, obstacle
  cylinders (wall, R + D, and the safe margin R + D + S), each UAV's path, the temporary
  goals (black dots), the nodes (blue circles) and the links between them.
* ``convergence.png`` -- like Fig. 7: best cost per PSO iteration, one line per search,
  coloured by UAV.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import LightSource
from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend
from matplotlib.patches import Circle

from planner.offline import SimulationResult
from skyrelay.outputs import save_figure

DPI = 120
_MARGIN_M = 80.0  # around everything that is drawn


def top_view(result: SimulationResult, report: dict[str, Any], path: Path) -> None:
    """Write the top view of the run to ``path``."""
    cfg = result.state.config
    terrain = cfg.terrain
    pts = [cfg.base_m[:2], cfg.target_m[:2]]
    pts += [p[:, :2] for p in result.paths_m.values() if len(p)]
    if len(cfg.obstacles):
        c, r = cfg.obstacles.centers_m, cfg.obstacles.radii_m[:, None]
        pts += [c - r, c + r]
    allpts = np.vstack([np.atleast_2d(p) for p in pts])
    x0, y0 = allpts.min(axis=0) - _MARGIN_M
    x1, y1 = allpts.max(axis=0) + _MARGIN_M
    xs = np.linspace(x0, x1, 300)
    ys = np.linspace(y0, y1, 300)
    gx, gy = np.meshgrid(xs, ys)
    heights = terrain.height_at(gx, gy)

    fig = Figure(figsize=(8, 8), dpi=DPI)
    ax = fig.subplots()
    shade = LightSource(azdeg=315, altdeg=45).shade(
        heights, cmap=colormaps["terrain"], vert_exag=2.0, blend_mode="soft"
    )
    ax.imshow(shade, extent=(x0, x1, y0, y1), origin="lower", alpha=0.9)
    contours = ax.contour(gx, gy, heights, levels=12, colors="k", linewidths=0.3, alpha=0.5)
    ax.clabel(contours, fontsize=6, fmt="%.0f")
    D, S = cfg.uav.size, cfg.uav.safe_distance
    for (cx, cy), radius in zip(cfg.obstacles.centers_m, cfg.obstacles.radii_m, strict=True):
        ax.add_patch(Circle((cx, cy), radius, color="dimgray", alpha=0.85, zorder=3))
        ax.add_patch(Circle((cx, cy), radius + D, fill=False, color="red", lw=0.8, zorder=3))
        ax.add_patch(
            Circle((cx, cy), radius + D + S, fill=False, color="red", lw=0.6, ls="--", zorder=3)
        )
    colours = colormaps["tab10"]
    for k, (uav_id, p) in enumerate(result.paths_m.items()):
        if len(p):
            ax.plot(
                p[:, 0],
                p[:, 1],
                "-",
                color=colours(k % 10),
                lw=1.4,
                zorder=4,
                label=f"UAV {uav_id}",
            )
    for u in report["uavs"]:
        goals = np.array(u["temporary_goal_points"]).reshape(-1, 3)
        if len(goals):
            ax.plot(goals[:, 0], goals[:, 1], "k.", ms=4, zorder=5)
    nodes = np.array([cfg.base_m, *result.state.nodes_m])
    ax.plot(nodes[:, 0], nodes[:, 1], "--", color="navy", lw=1.0, zorder=5)
    ax.plot(
        nodes[1:, 0],
        nodes[1:, 1],
        "o",
        mfc="none",
        mec="blue",
        ms=11,
        mew=2,
        zorder=6,
        label="nodes",
    )
    ax.plot(*cfg.base_m[:2], "s", color="black", ms=9, zorder=6, label="base station")
    ax.plot(*cfg.target_m[:2], "*", color="gold", mec="black", ms=16, zorder=6, label="destination")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    t = report["totals"]
    mean_link = t["mean_link_length_m"]
    ax.set_title(
        f"{report['mission']} (seed {report['seed']}, {report['controller']}): "
        f"{report['uav_count']} UAVs, mean link "
        f"{'-' if mean_link is None else f'{mean_link:.1f}'} m"
    )
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    save_figure(fig, path)


def convergence(report: dict[str, Any], path: Path) -> None:
    """Write the PSO convergence curves to ``path``."""
    fig = Figure(figsize=(8, 5), dpi=DPI)
    ax = fig.subplots()
    colours = colormaps["tab10"]
    uav_ids = sorted({c["uav"] for c in report["convergence"]})
    seen: set[int] = set()
    for c in report["convergence"]:
        costs = np.array([np.nan if v is None else v for v in c["best_cost"]], dtype=float)
        k = uav_ids.index(c["uav"])
        label = f"UAV {c['uav']}" if c["uav"] not in seen else None
        seen.add(c["uav"])
        ax.plot(
            np.arange(1, len(costs) + 1),
            costs,
            color=colours(k % 10),
            lw=1.0,
            alpha=0.8,
            label=label,
        )
    ax.set_xlabel("iteration")
    ax.set_ylabel("best cost F")
    ax.set_title(f"{report['mission']}: PSO convergence, one line per search")
    if seen:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def write_plots(result: SimulationResult, report: dict[str, Any], out_dir: Path) -> list[Path]:
    """Both pictures into ``out_dir``; returns their paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    top, conv = out_dir / "top_view.png", out_dir / "convergence.png"
    top_view(result, report, top)
    convergence(report, conv)
    return [top, conv]
