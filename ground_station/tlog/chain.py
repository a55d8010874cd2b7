"""Rebuild the relay chain over time from a mission and the vehicles' logged positions.

A tlog does not carry the planner's deployment states, so "Occupied" is inferred the
way it looks from outside: a UAV airborne and holding still (horizontal speed below
``SETTLE_SPEED_MPS``) for at least ``SETTLE_S``, Occupied from the moment it stopped.
The chain at time t is the base station, then the Occupied UAVs in the order they
first settled (the deployment sends them out one after another, each extending the
chain). A hop is within range when its 3-D length is
at most the mission's R_C; the chain is connected when every hop is, and it is *broken*
while some UAV is Occupied but a hop is out of range.

Positions are put in the mission frame with the mission's geodetic origin, or, when the
mission has none (the paper's pixel-frame scenarios), with the first vehicle's home
taken to be the base station, as the ground station anchors such missions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ground_station.mqtt.payloads import NetworkNode, chain_links
from ground_station.tlog.analysis import VehicleSeries
from ground_station.tlog.flight import airborne_mask, num
from planner import GeoOrigin, Mission, geodetic_to_mission, mission_to_geodetic

FloatArray = npt.NDArray[np.float64]

GRID_S = 0.5  # the planner's path sampling (DESIGN.md report.json "path")
SETTLE_SPEED_MPS = 0.5
SETTLE_S = 5.0
STALE_S = 5.0  # a position older than this is unknown


def mission_origin(
    mission: Mission, vehicles: dict[int, VehicleSeries]
) -> tuple[GeoOrigin, str] | None:
    """The origin to use and where it came from, or None without any position."""
    if mission.origin is not None:
        return mission.origin, "mission"
    for sysid in sorted(vehicles):
        v = vehicles[sysid]
        anchor = v.home
        if anchor is None and v.position:
            first = v.position[0]
            anchor = (first[1], first[2], first[3])
        if anchor is None:
            continue
        source = "home" if v.home is not None else "first fix"
        return _origin_placing(anchor[0], anchor[1], mission.base_m[:2]), (
            f"{source} of sysid {sysid} at the base"
        )
    return None


def _origin_placing(lat_deg: float, lon_deg: float, xy_m: FloatArray) -> GeoOrigin:
    """The origin from which (lat, lon) lies at mission-frame ``xy_m``.

    Kilometres from the origin the tangent plane is not symmetric (walking -x, -y from
    the point does not land on the origin to metres), so the guess is refined until the
    point maps to ``xy_m`` within a millimetre.
    """
    bx, by = float(xy_m[0]), float(xy_m[1])
    lat, lon, _ = mission_to_geodetic(-bx, -by, 0.0, GeoOrigin(lat_deg, lon_deg, 0.0))
    origin = GeoOrigin(float(lat), float(lon), 0.0)
    for _ in range(10):
        x, y, _ = geodetic_to_mission(lat_deg, lon_deg, 0.0, origin)
        ex, ey = bx - float(x), by - float(y)
        if math.hypot(ex, ey) < 1e-3:
            break
        lat, lon, _ = mission_to_geodetic(-ex, -ey, 0.0, origin)
        origin = GeoOrigin(float(lat), float(lon), 0.0)
    return origin


def _on_grid(
    v: VehicleSeries, origin: GeoOrigin, grid: FloatArray
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """(len(grid), 4) x, y, z, speed on the grid (NaN when stale); settled flags."""
    pos = v.positions()
    out = np.full((len(grid), 4), np.nan)
    if len(pos) < 2:
        return out, np.zeros(len(grid), bool)
    order = np.argsort(pos[:, 0], kind="stable")
    pos = pos[order]
    t = pos[:, 0]
    x, y, z = geodetic_to_mission(pos[:, 1], pos[:, 2], pos[:, 3], origin)
    speed = np.hypot(pos[:, 5], pos[:, 6])
    air = airborne_mask(v, pos).astype(np.float64)
    idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
    fresh = (grid >= t[0]) & (grid - t[idx] <= STALE_S)
    for col, series in enumerate((x, y, z, speed)):
        out[:, col] = np.where(fresh, np.interp(grid, t, series), np.nan)
    still = fresh & (air[idx] > 0) & (out[:, 3] < SETTLE_SPEED_MPS)
    # Looking back on the whole log, a UAV is Occupied for the whole of every run of
    # "still" that lasts SETTLE_S, from the moment it stopped.
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    settled = np.zeros(len(grid), bool)
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if (stop - start) * GRID_S >= SETTLE_S:
            settled[start:stop] = True
    return out, settled


@dataclass(frozen=True, slots=True, eq=False)
class ChainResult:
    section: dict[str, Any]  # the report's "chain" section, JSON-ready
    tracks_xy: dict[str, FloatArray]  # per UAV name, (n, 2) x, y on the grid (NaN: unknown)
    grid_s: FloatArray


def rebuild_chain(
    mission: Mission, vehicles: dict[int, VehicleSeries], *, end_s: float
) -> ChainResult:
    """The chain over the whole log, or a section that says why there is none."""
    anchor = mission_origin(mission, vehicles)
    if anchor is None or not vehicles:
        section = {"rebuilt": False, "reason": "no vehicle position in the log"}
        return ChainResult(section, {}, np.zeros(0))
    origin, origin_source = anchor
    r_c = float(mission.uav.comm_range)
    grid = np.arange(0.0, end_s + GRID_S, GRID_S)
    tracks: dict[int, FloatArray] = {}
    settled: dict[int, npt.NDArray[np.bool_]] = {}
    for sysid, v in vehicles.items():
        tracks[sysid], settled[sysid] = _on_grid(v, origin, grid)
    first_settled = {s: int(np.argmax(m)) for s, m in settled.items() if m.any()}
    order = sorted(first_settled, key=lambda s: (first_settled[s], s))
    bx, by, bz = (float(c) for c in mission.base_m)
    base = NetworkNode("base", bx, by, bz)
    tx, ty, tz = (float(c) for c in mission.target_m)
    target = NetworkNode("target", tx, ty, tz)

    def chain_at(k: int) -> list[NetworkNode]:
        nodes = [base]
        for s in order:
            if settled[s][k]:
                x, y, z, _ = tracks[s][k]
                nodes.append(NetworkNode(f"uav{s}", float(x), float(y), float(z), sysid=s))
        return nodes

    timeline: list[dict[str, Any]] = []
    broken: list[dict[str, Any]] = []
    series_t, series_max, series_ok = [], [], []
    last_key: tuple[Any, ...] | None = None
    open_break: dict[str, Any] | None = None
    final: list[NetworkNode] = [base]
    for k, t in enumerate(grid):
        chain = chain_at(k)
        links = chain_links(chain, r_c)
        connected = all(link["within_range"] for link in links)
        if len(chain) > 1:
            final = chain
            series_t.append(float(t))
            series_max.append(max(link["length_m"] for link in links))
            series_ok.append(connected)
        key = (tuple(n.id for n in chain), connected)
        if key != last_key:
            timeline.append(
                {
                    "t_s": num(t),
                    "chain": [n.id for n in chain],
                    "connected": connected,
                    "links_m": [num(link["length_m"], 1) for link in links],
                }
            )
            last_key = key
        is_broken = len(chain) > 1 and not connected
        if is_broken and open_break is None:
            worst = max(links, key=lambda link: link["length_m"])
            open_break = {
                "start_s": num(t),
                "worst_link": [worst["from"], worst["to"]],
                "worst_length_m": num(worst["length_m"], 1),
            }
        elif not is_broken and open_break is not None:
            broken.append({**open_break, "end_s": num(t)})
            open_break = None
    if open_break is not None:
        broken.append({**open_break, "end_s": num(grid[-1])})
    final_links = chain_links(final, r_c)
    lengths = [link["length_m"] for link in final_links]
    to_target = final[-1].distance_m(target)
    takeoff = min(
        (
            float(grid[np.argmax(np.isfinite(tr[:, 0]))])
            for tr in tracks.values()
            if np.isfinite(tr[:, 0]).any()
        ),
        default=0.0,
    )
    uavs = []
    for hop, node in enumerate(final[1:]):
        assert node.sysid is not None
        uavs.append(
            {
                "id": node.sysid,
                "name": node.id,
                "actual_position": [num(node.x_m, 2), num(node.y_m, 2), num(node.z_m, 2)],
                "link_length_m": num(lengths[hop], 2),
                "occupied_at_s": num(grid[first_settled[node.sysid]]),
                "deployment_time_s": num(grid[first_settled[node.sysid]] - takeoff, 1),
            }
        )
    deploy_s = [float(grid[first_settled[s]] - takeoff) for s in order if settled[s][-1]]
    clearance = _min_clearance(mission, tracks)
    section = {
        "rebuilt": True,
        "origin": {
            "lat_deg": origin.lat_deg,
            "lon_deg": origin.lon_deg,
            "alt_m": origin.alt_m,
            "source": origin_source,
        },
        "comm_range_m": r_c,
        "grid_s": GRID_S,
        "settle": {"speed_mps": SETTLE_SPEED_MPS, "duration_s": SETTLE_S},
        "uav_count": len(final) - 1,
        "uavs": uavs,
        "links": [
            {"from": lk["from"], "to": lk["to"], "length_m": num(lk["length_m"], 2)}
            for lk in final_links
        ],
        "totals": {
            "deployment_time_s": max(deploy_s, default=None),
            "mean_link_length_m": num(np.mean(lengths), 2) if lengths else None,
            "mean_link_length_excl_last_m": num(np.mean(lengths[:-1]), 2)
            if len(lengths) > 1
            else None,
            "max_link_length_m": num(max(lengths), 2) if lengths else None,
        },
        "constraints": {
            "all_links_within_range": bool(lengths) and max(lengths) <= r_c,
            "min_obstacle_clearance_m": clearance,
        },
        "reaches_target": to_target <= r_c,
        "last_node_to_target_m": num(to_target, 1),
        "broken": broken,
        "timeline": timeline,
        "series": {"t_s": series_t, "max_link_m": series_max, "connected": series_ok},
    }
    return ChainResult(section, {f"uav{s}": tr[:, :2] for s, tr in tracks.items()}, grid)


def _min_clearance(mission: Mission, tracks: dict[int, FloatArray]) -> float | None:
    """Closest horizontal approach of any airborne track to an obstacle wall it is under."""
    obstacles = mission.obstacles
    if len(obstacles) == 0:
        return None
    best = np.inf
    for tr in tracks.values():
        ok = np.isfinite(tr[:, 0])
        if not ok.any():
            continue
        xy, z = tr[ok, :2], tr[ok, 2]
        ground = mission.terrain.height_at(xy[:, 0], xy[:, 1])
        gaps = obstacles.center_distances(xy) - obstacles.radii_m[None, :]
        below = (z - ground)[:, None] <= obstacles.heights_m[None, :]  # inf: every height
        if below.any():
            best = min(best, float(np.where(below, gaps, np.inf).min()))
    return num(best, 2) if np.isfinite(best) else None
