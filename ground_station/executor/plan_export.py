"""``skyrelay gcs --dry-run``: the plan, computed offline, printed and written as a QGC ``.plan``.

The offline planner (``planner.simulate``: the same deployment step function and PSO the
live executor flies, with kinematic vehicles) gives the relay nodes, base first, and the
order in which the UAVs are dispatched to them. Nothing is armed; no vehicle is needed.

The ``.plan`` is QGroundControl's JSON plan format (``fileType`` "Plan", ``version`` 1;
``mission`` version 2 with SimpleItems; ``geoFence`` version 2; ``rallyPoints`` version 2):
one MAV_CMD_NAV_WAYPOINT (16) per node in chain order, in MAV_FRAME_GLOBAL (0: altitude
AMSL, the frame the live setpoints use too) with QGC's altitude mode "absolute" (2), the
mission's inclusion circle as the geofence (:func:`preflight_checks.mission_fence`) and
the base station as the rally point (its altitude above the planned home, as QGC reads
rally points). ``plannedHomePosition`` is the base station on the ground.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ground_station.preflight.checks import MissionFence, mission_fence
from planner import EventKind, GeoOrigin, Mission, SimulationResult, mission_to_geodetic
from skyrelay.outputs import write_atomic

MAV_CMD_NAV_WAYPOINT = 16
MAV_FRAME_GLOBAL = 0  # altitude AMSL
QGC_ALTITUDE_MODE_ABSOLUTE = 2  # QGroundControlQmlGlobal::AltitudeModeAbsolute
MAV_TYPE_QUADROTOR = 2
FIRMWARE_TYPES = {"generic": 0, "ardupilot": 3, "px4": 12}  # MAV_AUTOPILOT


class PlanError(Exception):
    """The mission cannot be exported (no geodetic origin); one line."""


@dataclass(frozen=True, slots=True)
class PlannedNode:
    """Node ``index`` of the chain (1 = first after the base station) and who holds it."""

    index: int
    uav_id: int | None
    position_m: tuple[float, float, float]  # mission frame
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    agl_m: float


@dataclass(frozen=True, slots=True)
class Dispatch:
    uav_id: int
    time_s: float
    task: str
    chain_index: int


@dataclass(frozen=True, slots=True)
class DryRunPlan:
    mission: Mission
    origin: GeoOrigin
    reached_target: bool
    reason: str
    base: PlannedNode  # index 0
    nodes: tuple[PlannedNode, ...]
    dispatches: tuple[Dispatch, ...]
    fence: MissionFence


def dry_run_plan(result: SimulationResult) -> DryRunPlan:
    """The nodes (lat/lon/alt) and the dispatch order of an offline run of the mission."""
    mission = result.mission
    origin = mission.origin
    if origin is None:
        raise PlanError(f"{mission.source}: terrain.origin: the mission has no geodetic origin; "
                        "a dry run needs one to give latitudes and longitudes")  # fmt: skip
    state = result.state
    owners = state.node_owner
    nodes = tuple(
        _node(mission, origin, i, owners[i - 1] if i - 1 < len(owners) else None, p)
        for i, p in enumerate(state.nodes_m, start=1)
    )
    dispatches = tuple(
        Dispatch(
            int(e.uav_id),
            float(e.time_s),
            str(e.data.get("task", "")),
            int(e.data.get("chain_index", 0)),
        )
        for e in result.events
        if e.kind is EventKind.DISPATCHED and e.uav_id is not None
    )
    return DryRunPlan(
        mission=mission,
        origin=origin,
        reached_target=result.reached_target,
        reason=state.reason,
        base=_node(mission, origin, 0, None, mission.base_m),
        nodes=nodes,
        dispatches=dispatches,
        fence=mission_fence(mission, origin),
    )


def _node(
    mission: Mission, origin: GeoOrigin, index: int, uav_id: int | None, p: Any
) -> PlannedNode:
    x, y, z = float(p[0]), float(p[1]), float(p[2])
    lat, lon, alt = mission_to_geodetic(x, y, z, origin)
    agl = z - mission.terrain.height_at_point(x, y)
    return PlannedNode(index, uav_id, (x, y, z), float(lat), float(lon), float(alt), agl)


def qgc_plan(plan: DryRunPlan, *, firmware: str = "generic") -> dict[str, Any]:
    """The plan as QGroundControl's ``.plan`` JSON (a dict ready for ``json.dump``)."""
    if firmware not in FIRMWARE_TYPES:
        raise ValueError(f"firmware must be one of {', '.join(FIRMWARE_TYPES)}, got {firmware!r}")
    mission = plan.mission
    ground_amsl = plan.origin.alt_m + mission.terrain.height_at_point(*plan.base.position_m[:2])
    items = [
        {
            "AMSLAltAboveTerrain": None,
            "Altitude": round(n.alt_amsl_m, 3),
            "AltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            "autoContinue": True,
            "command": MAV_CMD_NAV_WAYPOINT,
            "doJumpId": k,
            "frame": MAV_FRAME_GLOBAL,
            # hold, acceptance radius, pass radius, yaw (NaN = unchanged: null in QGC's JSON)
            "params": [
                0,
                mission.deployment.node_tolerance,
                0,
                None,
                n.lat_deg,
                n.lon_deg,
                round(n.alt_amsl_m, 3),
            ],
            "type": "SimpleItem",
        }
        for k, n in enumerate(plan.nodes, start=1)
    ]
    f = plan.fence
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "SkyRelay",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_TYPES[firmware],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "cruiseSpeed": mission.uav.max_speed,
            "hoverSpeed": mission.uav.max_speed,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            "plannedHomePosition": [plan.base.lat_deg, plan.base.lon_deg, round(ground_amsl, 3)],
            "items": items,
        },
        "geoFence": {
            "version": 2,
            "circles": [
                {
                    "circle": {
                        "center": [f.center_lat_deg, f.center_lon_deg],
                        "radius": round(f.radius_m, 3),
                    },
                    "inclusion": True,
                    "version": 1,
                }
            ],
            "polygons": [],
        },
        "rallyPoints": {
            "version": 2,
            "points": [
                [plan.base.lat_deg, plan.base.lon_deg, round(plan.base.alt_amsl_m - ground_amsl, 3)]
            ],
        },
    }


def write_plan(plan: DryRunPlan, path: Path, *, firmware: str = "generic") -> Path:
    """Write the ``.plan`` (OSError if it cannot be written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(qgc_plan(plan, firmware=firmware), indent=4, allow_nan=False)
    write_atomic(path, text + "\n")
    return path


def describe(plan: DryRunPlan) -> str:
    """The plan for people: nodes in lat/lon/alt, then the order of dispatch."""
    m = plan.mission
    o = plan.origin
    end = "reaches the destination" if plan.reached_target else f"does not: {plan.reason}"
    lines = [
        f"dry run: {m.name} (seed {m.seed}), planned offline; the chain {end}",
        f"mission frame origin {o.lat_deg:.7f}, {o.lon_deg:.7f}, {o.alt_m:.1f} m AMSL; "
        "altitudes AMSL (MAV_FRAME_GLOBAL), AGL over the DEM",
        f"{'node':>4}  {'UAV':>3}  {'lat_deg':>12}  {'lon_deg':>13}  {'alt_amsl_m':>10}  "
        f"{'agl_m':>6}  {'hop_m':>7}",
    ]
    previous = plan.base
    for n in (plan.base, *plan.nodes):
        hop = math.dist(previous.position_m, n.position_m)
        uav = "-" if n.uav_id is None else str(n.uav_id)
        label = "base" if n.index == 0 else str(n.index)
        lines.append(f"{label:>4}  {uav:>3}  {n.lat_deg:12.7f}  {n.lon_deg:13.7f}  "
                     f"{n.alt_amsl_m:10.1f}  {n.agl_m:6.1f}  {hop:7.1f}")  # fmt: skip
        previous = n
    lines.append("order of dispatch (UAV 1 is the vehicle whose home lies furthest towards "
                 "the destination):")  # fmt: skip
    lines += [
        f"  {k}. t {d.time_s:7.1f} s: UAV {d.uav_id} -> node {d.chain_index} ({d.task})"
        for k, d in enumerate(plan.dispatches, start=1)
    ]
    f = plan.fence
    lines.append(f"geofence: inclusion circle r {f.radius_m:.0f} m at {f.center_lat_deg:.7f}, "
                 f"{f.center_lon_deg:.7f}; ceiling {f.top_amsl_m:.0f} m AMSL")  # fmt: skip
    return "\n".join(lines)


def plan_nodes(plan_json: dict[str, Any]) -> Sequence[tuple[float, float, float]]:
    """(lat, lon, alt) of every waypoint of a ``.plan`` (what a reader of the file sees)."""
    return [
        (float(i["params"][4]), float(i["params"][5]), float(i["params"][6]))
        for i in plan_json["mission"]["items"]
        if i.get("type") == "SimpleItem" and i.get("command") == MAV_CMD_NAV_WAYPOINT
    ]
