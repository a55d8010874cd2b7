"""The report's pictures: track map, altitude and speed, link quality, chain over time.

Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot state, no
backend switch at import). Every picture is written even when the log lacks its data,
with a note saying so, so that report.md's links always resolve.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ground_station.tlog.analysis import TlogAnalysis
from skyrelay.outputs import save_figure

if TYPE_CHECKING:
    from ground_station.tlog.chain import ChainResult
    from planner import Mission

DPI = 110


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    save_figure(fig, path, dpi=DPI)


def _no_data(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this log", ha="center", va="center", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def track_map(
    analysis: TlogAnalysis, path: Path, mission: Mission | None, chain: ChainResult | None
) -> None:
    fig = Figure(figsize=(8, 7), layout="constrained")
    ax = fig.add_subplot()
    if mission is not None and chain is not None and chain.tracks_xy:
        _mission_map(ax, fig, mission, chain)
    else:
        drawn = False
        for sysid, v in sorted(analysis.vehicles.items()):
            pos = v.positions()
            if len(pos) < 1:
                continue
            ax.plot(pos[:, 2], pos[:, 1], lw=1.2, label=f"sysid {sysid}")
            ax.plot(pos[0, 2], pos[0, 1], "o", color="green", ms=5)
            ax.plot(pos[-1, 2], pos[-1, 1], "s", color="black", ms=5)
            drawn = True
        if drawn:
            lat0 = np.nanmean(
                [v.positions()[:, 1].mean() for v in analysis.vehicles.values() if v.position]
            )
            ax.set_aspect(1 / np.cos(np.radians(lat0)))
            ax.set_xlabel("longitude [deg]")
            ax.set_ylabel("latitude [deg]")
            ax.ticklabel_format(useOffset=False)
            ax.legend(loc="best", fontsize=8)
        else:
            _no_data(ax, "position")
    ax.set_title(f"Track map: {Path(analysis.path).name}")
    _save(fig, path)


def _mission_map(ax: Axes, fig: Figure, mission: Mission, chain: ChainResult) -> None:
    terrain = mission.terrain
    points = [np.asarray(mission.base_m[:2]), np.asarray(mission.target_m[:2])]
    for xy in chain.tracks_xy.values():
        ok = np.isfinite(xy[:, 0])
        if ok.any():
            points.append(xy[ok])
    every = np.vstack([np.atleast_2d(p) for p in points])
    margin = max(50.0, 0.1 * float(np.ptp(every, axis=0).max()))
    lo, hi = every.min(axis=0) - margin, every.max(axis=0) + margin
    extent = (
        terrain.x0_m - terrain.dx_m / 2,
        terrain.x_max_m + terrain.dx_m / 2,
        terrain.y0_m - terrain.dy_m / 2,
        terrain.y_max_m + terrain.dy_m / 2,
    )
    image = ax.imshow(terrain.heights_m, origin="lower", extent=extent, cmap="terrain")
    fig.colorbar(image, ax=ax, label="terrain [m AMSL]", shrink=0.8)
    for (cx, cy), r in zip(mission.obstacles.centers_m, mission.obstacles.radii_m, strict=True):
        ax.add_patch(Circle((cx, cy), r, color="red", alpha=0.35))
    for name, xy in sorted(chain.tracks_xy.items()):
        ax.plot(xy[:, 0], xy[:, 1], lw=1.2, label=name)
    final = chain.section.get("uavs", [])
    hops = [mission.base_m[:2]] + [u["actual_position"][:2] for u in final]
    if len(hops) > 1:
        h = np.asarray(hops, np.float64)
        ax.plot(h[:, 0], h[:, 1], "--", color="black", lw=1, label="final chain")
    ax.plot(*mission.base_m[:2], "^", color="blue", ms=10, label="base")
    ax.plot(*mission.target_m[:2], "*", color="magenta", ms=13, label="target")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.legend(loc="best", fontsize=8)


def altitude_speed(analysis: TlogAnalysis, path: Path) -> None:
    fig = Figure(figsize=(9, 6), layout="constrained")
    alt_ax, spd_ax = fig.subplots(2, 1, sharex=True)
    drawn = False
    for sysid, v in sorted(analysis.vehicles.items()):
        pos = v.positions()
        if not len(pos):
            continue
        alt_ax.plot(pos[:, 0], pos[:, 4], lw=1, label=f"sysid {sysid} relative")
        spd_ax.plot(pos[:, 0], np.hypot(pos[:, 5], pos[:, 6]), lw=1, label=f"sysid {sysid}")
        drawn = True
    if drawn:
        alt_ax.set_ylabel("altitude above home [m]")
        spd_ax.set_ylabel("ground speed [m/s]")
        spd_ax.set_xlabel("time since log start [s]")
        alt_ax.legend(loc="best", fontsize=8)
        alt_ax.grid(alpha=0.3)
        spd_ax.grid(alpha=0.3)
    else:
        _no_data(alt_ax, "GLOBAL_POSITION_INT")
        _no_data(spd_ax, "GLOBAL_POSITION_INT")
    alt_ax.set_title("Altitude and speed")
    _save(fig, path)


def link_quality(analysis: TlogAnalysis, path: Path, vehicle_sysids: Sequence[int]) -> None:
    fig = Figure(figsize=(9, 6), layout="constrained")
    radio_ax, loss_ax = fig.subplots(2, 1, sharex=True)
    if analysis.radios:
        for (sysid, compid), radio in sorted(analysis.radios.items()):
            a = radio.array()
            tag = f"{sysid}/{compid}"
            radio_ax.plot(a[:, 0], a[:, 1], lw=1, label=f"rssi ({tag})")
            radio_ax.plot(a[:, 0], a[:, 2], lw=1, label=f"remrssi ({tag})")
            radio_ax.plot(a[:, 0], a[:, 3], lw=0.8, ls=":", label=f"noise ({tag})")
            radio_ax.plot(a[:, 0], a[:, 4], lw=0.8, ls=":", label=f"remnoise ({tag})")
        radio_ax.set_ylabel("RADIO_STATUS [radio units]")
        radio_ax.legend(loc="best", fontsize=7, ncol=2)
        radio_ax.grid(alpha=0.3)
    else:
        _no_data(radio_ax, "RADIO_STATUS")
    shown = [s for s in analysis.streams if s.sysid in vehicle_sysids] or analysis.streams
    for s in shown:
        loss_ax.step(
            s.windows_t_s, s.windows_loss_pct, where="post", label=f"{s.sysid}/{s.compid}", lw=1
        )
    if shown:
        loss_ax.set_ylabel("packet loss per 10 s [%]")
        loss_ax.set_xlabel("time since log start [s]")
        loss_ax.legend(loc="best", fontsize=7, title="sysid/compid")
        loss_ax.grid(alpha=0.3)
    else:
        _no_data(loss_ax, "packets")
    radio_ax.set_title("Link quality")
    _save(fig, path)


def chain_over_time(chain: ChainResult, path: Path) -> None:
    fig = Figure(figsize=(9, 4), layout="constrained")
    ax = fig.add_subplot()
    series = chain.section.get("series", {})
    t = np.asarray(series.get("t_s", []), np.float64)
    if t.size:
        longest = np.asarray(series["max_link_m"], np.float64)
        ok = np.asarray(series["connected"], bool)
        ax.plot(t, longest, lw=1.2, label="longest hop")
        ax.axhline(chain.section["comm_range_m"], color="red", ls="--", lw=1, label="R_C")
        ax.fill_between(
            t,
            0,
            longest.max() * 1.05,
            where=~ok,
            color="red",
            alpha=0.15,
            step="post",
            label="chain broken",
        )
        ax.set_xlabel("time since log start [s]")
        ax.set_ylabel("longest hop [m]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
    else:
        _no_data(ax, "Occupied relay")
    ax.set_title("Relay chain over time")
    _save(fig, path)
