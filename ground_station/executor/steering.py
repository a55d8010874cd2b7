"""Per-step decisions of the executor, as pure functions of the planner's state and what
the vehicles reported: the setpoint target of each vehicle, whether the coming step may
run a search (and so belongs in a worker thread), whether a finished chain has settled."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.setpoints import Target, carrot
from planner import (
    WATCHDOG_WINDOW_S,
    Command,
    DeploymentConfig,
    DeploymentState,
    Leg,
    Observation,
    Phase,
    Status,
)

FloatArray = npt.NDArray[np.float64]


def targets_for(
    state: DeploymentState,
    commands: Sequence[Command],
    by_uav: Mapping[int, FleetVehicle],
    stations: Mapping[int, FloatArray],
    *,
    now_s: float,
    lead_s: float,
    stale_after_s: float,
) -> list[Target]:
    """One target per airborne vehicle still in the mission: a UAV not dispatched yet
    hovers at its own station (over its home, not at the base where the planner puts
    it: the spares would all fly to one point); a relay holds its station (its node, kept
    inside the constraints); a flying UAV gets its carrot, or holds where it was last
    seen while its position is stale."""
    targets: list[Target] = []
    for cmd in commands:
        v = by_uav.get(cmd.uav_id)
        if v is None or v.lost or not v.airborne:
            continue
        u = state.uav(cmd.uav_id)
        here = v.extra.get("position_m")
        if u.phase is Phase.UNASSIGNED:
            assert v.station_m is not None
            targets.append(Target(v.sysid, v.station_m))
        elif cmd.hold:
            targets.append(Target(v.sysid, stations.get(cmd.uav_id, cmd.goal_m)))
        elif here is None or now_s - v.last_fix_s > stale_after_s:
            targets.append(Target(v.sysid, here if here is not None else cmd.goal_m))
        else:
            c = carrot(here, cmd.velocity_mps, lead_s)
            targets.append(Target(v.sysid, c.position_m, c.velocity_mps))
    return targets


def may_search(
    state: DeploymentState,
    observations: Sequence[Observation],
    config: DeploymentConfig,
    control_period_s: float,
) -> bool:
    """Whether the next step may search or plan (slow): a UAV near the end of its leg, a
    watchdog about to trip, nobody flying while the chain is unfinished. A wrong "no"
    costs one step run on the event loop, a few milliseconds at worst."""
    reach = 3.0 * config.uav.max_speed * control_period_s + 1.0
    near = max(config.deployment.node_tolerance, config.deployment.waypoint_tolerance) + reach
    seen = {o.uav_id: o.position_m for o in observations if o.available}
    window = WATCHDOG_WINDOW_S - 3.0 * control_period_s
    flying = False
    for u in state.uavs:
        if not u.flying:
            continue
        flying = True
        if u.goal_m is None or u.leg is Leg.HOLD:
            return True
        here = seen.get(u.uav_id, u.position_m)
        if float(np.linalg.norm(here - u.goal_m)) < near:
            return True
        if state.time_s - u.watchdog.since_s > window:
            return True
    return not flying and state.status is Status.RUNNING


def settled(
    state: DeploymentState,
    by_uav: Mapping[int, FleetVehicle],
    stations: Mapping[int, FloatArray],
    tolerance_m: float,
) -> bool:
    """Every relay still flying is at its station, nearly still (the report measures it)."""
    for owner in state.node_owner:
        if owner is None:
            continue
        v = by_uav.get(owner)
        if v is None or v.lost:
            continue
        here, station = v.extra.get("position_m"), stations.get(owner)
        vel = v.latest().velocity_ned_mps
        if here is None or station is None or vel is None:
            return False
        gap = float(np.linalg.norm(here - station))
        if gap > tolerance_m or math.hypot(vel[0], vel[1]) > tolerance_m:
            return False
    return True
