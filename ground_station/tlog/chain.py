"""Rebuild the relay chain over time from a mission and the vehicles' logged positions.

A tlog does not carry the planner's deployment states, so "Occupied" is inferred the
way it looks from outside: a UAV airborne and armed, away from where it took off
(``LAUNCH_RADIUS_M``; spares and UAVs waiting for their turn hover there) and holding
still (horizontal speed below ``SETTLE_SPEED_MPS``) for at least ``SETTLE_S``, Occupied
from the moment it stopped. The chain at time t starts at the base station and goes on
to the nearest Occupied UAV not yet in it, hop after hop (a chain repaired by a spare
keeps its geometric order). A hop is usable when its 3-D length is within the radio's
reach (R_C plus ``[radio] range_margin_m``, as the network emulator judges); the chain is
connected when every hop is, and it is *broken* from when some UAV is Occupied but a hop
is out of reach until it is connected again (UAVs beyond a break fly their failsafes, so
a chain of no UAV at all keeps a break open). It is *complete* once it is connected and a
UAV occupies the destination itself (within ``TARGET_TOLERANCE_M``); the final chain is
the last complete one (else the last with the most UAVs), as the run's own report
describes the chain it built.

Times are on the vehicles' clock (GLOBAL_POSITION_INT ``time_boot_ms``), fitted against
the log's: a SIL run at ``--speedup`` 20 logs 20 simulated seconds per second, and its
report speaks in mission seconds. Metrics use the run's report names
(``mean_link_length_m`` excludes the last link, to the destination).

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
from ground_station.tlog.flight import airborne_mask, armed_mask, num
from planner import (
    GeoOrigin,
    LinkModel,
    Mission,
    geodetic_to_mission,
    origin_placing,
    segment_distances,
)

FloatArray = npt.NDArray[np.float64]

GRID_S = 0.5  # the planner's path sampling (DESIGN.md report.json "path")
SETTLE_SPEED_MPS = 0.5
SETTLE_S = 5.0
END_SETTLE_S = 1.0
STALE_S = 5.0  # a position older than this is unknown
LAUNCH_RADIUS_M = 10.0
TARGET_TOLERANCE_M = 10.0
NODE_TOLERANCE_M = 10.0
CLOCK_RATIO_SNAP = 0.02  # within 2 % of the log's pace: a real-time clock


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
        bx, by = float(mission.base_m[0]), float(mission.base_m[1])
        return origin_placing(anchor[0], anchor[1], (bx, by)), (
            f"{source} of sysid {sysid} at the base"
        )
    return None


def clock_ratio(vehicles: dict[int, VehicleSeries]) -> float:
    """Vehicle seconds per log second: the median over vehicles of the slope of their
    clock against the log's (a reboot's jump is one outlier among many steps)."""
    slopes = []
    for v in vehicles.values():
        c = np.asarray(v.clock, np.float64).reshape(-1, 2)
        if len(c) < 3:
            continue
        dt, dc = np.diff(c[:, 0]), np.diff(c[:, 1])
        ok = (dt > 0) & (dc > 0)
        if ok.sum() >= 2 and c[-1, 0] - c[0, 0] >= 1.0:
            # summed over the steps, so that the log's timestamp jitter averages out
            slopes.append(float(dc[ok].sum() / dt[ok].sum()))
    if not slopes:
        return 1.0
    ratio = float(np.median(slopes))
    return 1.0 if abs(ratio - 1.0) <= CLOCK_RATIO_SNAP else ratio


def _on_grid(
    v: VehicleSeries, origin: GeoOrigin, grid: FloatArray, ratio: float
) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_], float | None]:
    """(len(grid), 4) x, y, z, speed on the grid (NaN when stale); settled flags (away
    from the launch point); flying flags (fresh, airborne and armed); when it set off from
    the launch point (None: never)."""
    pos = v.positions()
    out = np.full((len(grid), 4), np.nan)
    if len(pos) < 2:
        return out, np.zeros(len(grid), bool), np.zeros(len(grid), bool), None
    order = np.argsort(pos[:, 0], kind="stable")
    pos = pos[order]
    # on the log's clock, as its states; a disarmed vehicle still falling relays nobody
    air = (airborne_mask(v, pos) & armed_mask(v, pos[:, 0])).astype(np.float64)
    t = pos[:, 0] * ratio
    x, y, z = geodetic_to_mission(pos[:, 1], pos[:, 2], pos[:, 3], origin)
    speed = np.hypot(pos[:, 5], pos[:, 6])
    idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
    fresh = (grid >= t[0]) & (grid - t[idx] <= STALE_S)
    for col, series in enumerate((x, y, z, speed)):
        out[:, col] = np.where(fresh, np.interp(grid, t, series), np.nan)
    flying = fresh & (air[idx] > 0)
    if not flying.any():
        return out, np.zeros(len(grid), bool), flying, None
    launch = out[int(np.argmax(flying)), :2]
    away = np.hypot(out[:, 0] - launch[0], out[:, 1] - launch[1]) > LAUNCH_RADIUS_M
    departed = None
    if (flying & away).any():  # the start of the move that first took it away
        first_away = int(np.argmax(flying & away))
        resting = np.flatnonzero(flying[:first_away] & (out[:first_away, 3] < SETTLE_SPEED_MPS))
        departed = float(grid[resting[-1] if len(resting) else first_away])
    still = flying & away & (out[:, 3] < SETTLE_SPEED_MPS)
    # Looking back on the whole log, a UAV is Occupied for the whole of every run of
    # "still" that lasts SETTLE_S, from the moment it stopped; a hold the end of its data
    # cut short (a run ends soon after its chain is complete) counts from END_SETTLE_S.
    last_fresh = int(np.flatnonzero(fresh)[-1])
    settled = np.zeros(len(grid), bool)
    for start, stop in _runs(still, grid):
        need = END_SETTLE_S if stop > last_fresh else SETTLE_S
        if grid[stop - 1] - grid[start] + GRID_S >= need - 1e-9:
            settled[start:stop] = True
    return out, settled, flying, departed


def _grid(vehicles: dict[int, VehicleSeries], ratio: float, end_s: float) -> FloatArray:
    """The times (on the vehicles' clock) at which the chain is judged: every GRID_S from
    0 to the log's end, except where no vehicle's position is fresh (nothing changes
    there: the chain is the base alone). Its size follows the samples, never the log's
    span (a log that spans years, as a damaged or spliced one may, costs what its records
    cost); ``_runs`` splits runs at the gaps."""
    times = [v.positions()[:, 0] * ratio for v in vehicles.values()]
    t = np.concatenate(times) if times else np.zeros(0)
    t = t[np.isfinite(t)]
    end_k = max(0, math.ceil(end_s * ratio / GRID_S - 1e-9))
    # per sample, the grid steps where it is fresh, and one past (where it went stale)
    lo = np.floor(t / GRID_S).astype(np.int64)
    hi = np.floor((t + STALE_S) / GRID_S).astype(np.int64) + 1
    order = np.argsort(lo, kind="stable")
    lo, hi = lo[order], np.maximum.accumulate(hi[order]) if hi.size else hi
    ks: list[npt.NDArray[np.int64]] = [np.array([0, end_k], np.int64)]
    if lo.size:  # merge the overlapping ranges, then spell each out
        starts = np.r_[True, lo[1:] > hi[:-1]]
        first, last = lo[starts], np.r_[hi[np.flatnonzero(starts)[1:] - 1], hi[-1]]
        for a, b in zip(first.tolist(), last.tolist(), strict=True):
            ks.append(np.arange(a, b + 1, dtype=np.int64))
    grid: FloatArray = np.unique(np.concatenate(ks)).astype(np.float64) * GRID_S
    return grid


def _xyz(row: FloatArray) -> tuple[float, float, float]:
    return float(row[0]), float(row[1]), float(row[2])


def _runs(flags: npt.NDArray[np.bool_], grid: FloatArray) -> list[tuple[int, int]]:
    """(start, stop) of each run of True on ``grid``, split where the grid has a gap."""
    joined = np.r_[False, flags[1:] & flags[:-1] & (np.diff(grid) <= GRID_S * 1.5)]
    starts = np.flatnonzero(flags & ~joined)
    stops = np.flatnonzero(flags & ~np.r_[joined[1:], False]) + 1
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


@dataclass(frozen=True, slots=True, eq=False)
class ChainResult:
    section: dict[str, Any]  # the report's "chain" section, JSON-ready
    tracks_xy: dict[str, FloatArray]  # per UAV name, (n, 2) x, y on the grid (NaN: unknown)
    grid_s: FloatArray


def rebuild_chain(
    mission: Mission, vehicles: dict[int, VehicleSeries], *, end_s: float
) -> ChainResult:
    """The chain over the whole log (``end_s``: its length in log seconds), or a section
    that says why there is none."""
    anchor = mission_origin(mission, vehicles)
    if anchor is None or not vehicles:
        section = {"rebuilt": False, "reason": "no vehicle position in the log"}
        return ChainResult(section, {}, np.zeros(0))
    origin, origin_source = anchor
    r_c = float(mission.uav.comm_range)
    # whether two nodes talk: the radio's reach (R_C plus [radio] range_margin_m), as the
    # network emulator judges; the run's constraint "within range" stays R_C itself
    reach = LinkModel.from_mission(mission).reach_m
    ratio = clock_ratio(vehicles)
    grid = _grid(vehicles, ratio, end_s)
    tracks: dict[int, FloatArray] = {}
    settled: dict[int, npt.NDArray[np.bool_]] = {}
    flying: dict[int, npt.NDArray[np.bool_]] = {}
    departed: dict[int, float | None] = {}
    for sysid, v in vehicles.items():
        tracks[sysid], settled[sysid], flying[sysid], departed[sysid] = _on_grid(
            v, origin, grid, ratio
        )
    bx, by, bz = (float(c) for c in mission.base_m)
    base = NetworkNode("base", bx, by, bz)
    tx, ty, tz = (float(c) for c in mission.target_m)
    target = NetworkNode("target", tx, ty, tz)

    def chain_at(k: int) -> list[NetworkNode]:
        left = [
            NetworkNode(f"uav{s}", *_xyz(tracks[s][k]), sysid=s)
            for s in sorted(settled)
            if settled[s][k]
        ]
        nodes = [base]
        while left:  # the nearest next: a relay chain's order, whatever the arrivals'
            nxt = min(left, key=lambda n: (nodes[-1].distance_m(n), n.sysid))
            left.remove(nxt)
            nodes.append(nxt)
        return nodes

    timeline: list[dict[str, Any]] = []
    broken: list[dict[str, Any]] = []
    series_t, series_max, series_ok = [], [], []
    last_key: tuple[Any, ...] | None = None
    open_break: dict[str, Any] | None = None
    previous: list[NetworkNode] = [base]
    longest: list[NetworkNode] = [base]
    complete: list[NetworkNode] | None = None
    complete_at: float | None = None
    for k, t in enumerate(grid):
        chain = chain_at(k)
        links = chain_links(chain, reach)
        connected = all(link["within_range"] for link in links)
        if len(chain) > 1:
            if len(chain) >= len(longest) and complete is None:
                longest = chain
            if connected and chain[-1].distance_m(target) <= TARGET_TOLERANCE_M:
                complete = chain
                complete_at = float(t) if complete_at is None else complete_at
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
        # no UAV holding still (those beyond a break fly their failsafes) keeps a break open;
        # and a relay of the chain that vanished (silent, or no longer flying) breaks it
        # even when the UAVs beyond it set off in the same moment (their failsafes, as the
        # ground station lost them through it), leaving the base alone
        # (the log's own end, when nobody is heard any more, is not one)
        heard = any(bool(np.isfinite(tracks[s][k, 0])) for s in tracks)
        vanished = [
            n for n in previous[1:] if heard and n.sysid is not None and not flying[n.sysid][k]
        ]
        is_broken = not connected if len(chain) > 1 else open_break is not None or bool(vanished)
        if is_broken and open_break is None and len(chain) == 1:
            gone = vanished[0]
            open_break = {
                "start_s": num(t),
                "worst_link": [previous[previous.index(gone) - 1].id, gone.id],
                "worst_length_m": None,
            }
        elif is_broken and open_break is None:
            worst = max(links, key=lambda link: link["length_m"])
            open_break = {
                "start_s": num(t),
                "worst_link": [worst["from"], worst["to"]],
                "worst_length_m": num(worst["length_m"], 1),
            }
        elif not is_broken and open_break is not None:
            broken.append({**open_break, "end_s": num(t)})
            open_break = None
        previous = chain
    if open_break is not None:
        broken.append({**open_break, "end_s": num(grid[-1])})
    final = complete if complete is not None else longest
    final_links = chain_links(final, r_c)
    lengths = [link["length_m"] for link in final_links]
    to_target = final[-1].distance_m(target)
    starts = [d for d in departed.values() if d is not None]
    first_departure = min(starts, default=None)
    uavs = []
    for hop, node in enumerate(final[1:]):
        assert node.sysid is not None
        # from its first hold where it is in the final chain (a pause on its way to
        # the node is not its Occupied moment; leaving the node and coming back keeps it)
        track = tracks[node.sysid]
        near = np.hypot(track[:, 0] - node.x_m, track[:, 1] - node.y_m) <= NODE_TOLERANCE_M
        occupied_at = float(grid[int(np.argmax(settled[node.sysid] & near))])
        dep = departed[node.sysid]
        uavs.append(
            {
                "id": node.sysid,
                "name": node.id,
                "actual_position": [num(node.x_m, 2), num(node.y_m, 2), num(node.z_m, 2)],
                "link_length_m": num(lengths[hop], 2),
                "occupied_at_s": num(occupied_at),
                "deployment_time_s": None if dep is None else num(occupied_at - dep, 1),
            }
        )
    deployment_s = (
        None
        if complete_at is None or first_departure is None
        else num(complete_at - first_departure, 1)
    )
    clearance = _min_clearance(mission, vehicles, origin)
    section = {
        "rebuilt": True,
        "origin": {
            "lat_deg": origin.lat_deg,
            "lon_deg": origin.lon_deg,
            "alt_m": origin.alt_m,
            "source": origin_source,
        },
        "comm_range_m": r_c,
        "reach_m": reach,
        "clock_ratio": num(ratio, 4),
        "grid_s": GRID_S,
        "settle": {
            "speed_mps": SETTLE_SPEED_MPS,
            "duration_s": SETTLE_S,
            "launch_radius_m": LAUNCH_RADIUS_M,
        },
        "uav_count": len(final) - 1,
        "uavs": uavs,
        "links": [
            {"from": lk["from"], "to": lk["to"], "length_m": num(lk["length_m"], 2)}
            for lk in final_links
        ],
        "totals": {
            "deployment_time_s": deployment_s,
            "mean_link_length_m": num(np.mean(lengths[:-1]), 2) if len(lengths) > 1 else None,
            "mean_link_length_all_m": num(np.mean(lengths), 2) if lengths else None,
            "max_link_length_m": num(max(lengths), 2) if lengths else None,
        },
        "constraints": {
            "all_links_within_range": bool(lengths) and max(lengths) <= r_c,
            "min_obstacle_clearance_m": clearance,
        },
        "complete": complete is not None,
        "complete_at_s": num(complete_at) if complete_at is not None else None,
        "reaches_target": to_target <= r_c,
        "last_node_to_target_m": num(to_target, 1),
        "broken": broken,
        "timeline": timeline,
        "series": {"t_s": series_t, "max_link_m": series_max, "connected": series_ok},
    }
    return ChainResult(section, {f"uav{s}": tr[:, :2] for s, tr in tracks.items()}, grid)


def _min_clearance(
    mission: Mission, vehicles: dict[int, VehicleSeries], origin: GeoOrigin
) -> float | None:
    """As the run's own report: the smallest horizontal gap to any obstacle's R + D over
    every segment between two consecutive positions of every airborne vehicle."""
    obstacles = mission.obstacles
    if len(obstacles) == 0:
        return None
    walls = obstacles.radii_m + float(mission.uav.size)
    best = np.inf
    for v in vehicles.values():
        pos = v.positions()
        if len(pos) < 2:
            continue
        pos = pos[np.argsort(pos[:, 0], kind="stable")]
        air = airborne_mask(v, pos)
        x, y, _ = geodetic_to_mission(pos[:, 1], pos[:, 2], pos[:, 3], origin)
        xy = np.column_stack([x, y])
        both = air[:-1] & air[1:]
        if both.any():
            gaps = segment_distances(xy[:-1][both], xy[1:][both], obstacles.centers_m) - walls
            best = min(best, float(gaps.min()))
    return num(best, 2) if np.isfinite(best) else None
