"""How a UAV flies the leg the state machine gave it: progress along it and the command.

Paper controller: the goal is the next node (passed within ``node_tolerance``) or the
point being explored, and the command is the behaviour sum of :mod:`planner.behaviours`.
Safe controller (and any UAV recovering from a watchdog trip): the goal is a pursuit point
``b_m2g`` ahead on the leg's planned route -- so move-to-goal stays at full strength until
the end of the route, where it slows down as the paper's f_m2g does -- and the behaviour
sum goes through the clearance filter of :mod:`planner.safety`.
"""

from __future__ import annotations

import math

import numpy as np

from planner import flight_kernel as kernel
from planner.behaviours import gains
from planner.deployment_types import (
    Command,
    DeploymentConfig,
    DeploymentState,
    FloatArray,
    Phase,
    UavState,
    evolve,
)
from planner.repair import airborne as above_ground

_EMPTY_OTHERS = np.zeros((0, 3))
_NO_FILTER = np.zeros(0)  # the paper controller: no clearance filter


def lookahead_m(cfg: DeploymentConfig) -> float:
    return cfg.behavior.b_m2g


def update_progress(cfg: DeploymentConfig, u: UavState) -> UavState:
    """Move the UAV's progress marker along its route, or on to the next node to pass."""
    if u.route is not None:
        window = 2.0 * lookahead_m(cfg)
        s = u.route.advance(u.position_m, u.route_s, window)
        if s != u.route_s:
            return evolve(u, route_s=s)
        return u
    k = u.via_index
    if k < len(u.vias) - 1:
        d = u.vias[k] - u.position_m
        if math.sqrt(float(d @ d)) < cfg.deployment.node_tolerance:
            return evolve(u, via_index=k + 1)
    return u


def steering_point(cfg: DeploymentConfig, u: UavState) -> FloatArray:
    """The point the UAV steers to now."""
    if u.route is not None:
        return u.route.point_at(u.route_s + lookahead_m(cfg))
    if u.vias:
        return u.vias[u.via_index]
    assert u.goal_m is not None
    return u.goal_m


def remaining_m(u: UavState) -> float:
    """Distance still to fly on the leg (the watchdog's progress measure)."""
    if u.route is not None:
        return u.route.remaining_m(u.position_m, u.route_s)
    if not u.vias:
        return 0.0
    k = u.via_index
    d = u.vias[k] - u.position_m
    left = math.sqrt(float(d @ d))
    for a, b in zip(u.vias[k:-1], u.vias[k + 1 :], strict=False):
        left += float(np.linalg.norm(b - a))
    return left


def commands_for(state: DeploymentState) -> tuple[Command, ...]:
    """One command per vehicle that is not lost; separation is kept from every airborne
    UAV and from the last known position of each lost one that may still fly there
    (``hazard``, :mod:`planner.repair`)."""
    cfg = state.config
    airborne = [
        u
        for u in state.uavs
        if u.phase in (Phase.ASSIGNED, Phase.EXPLORE, Phase.OCCUPIED)
        or (u.phase is Phase.LOST and u.hazard and above_ground(cfg, u.position_m))
    ]
    positions: FloatArray | None = None  # of the airborne, once a flying UAV needs them
    commands: list[Command] = []
    b = cfg.behavior
    for u in state.uavs:
        if u.phase is Phase.LOST:
            continue
        if not u.flying:
            station = u.goal_m if u.goal_m is not None else u.position_m
            v = kernel.hold(u.position_m, station, b.a_m2g, b.b_m2g, cfg.uav.max_speed)
            v.setflags(write=False)
            commands.append(Command(u.uav_id, v, station, True))
            continue
        if positions is None:
            positions = np.array([o.position_m for o in airborne]) if airborne else _EMPTY_OTHERS
        others = positions[[o.uav_id != u.uav_id for o in airborne]] if airborne else positions
        v = fly(cfg, u, others)
        v.setflags(write=False)
        commands.append(Command(u.uav_id, v, steering_point(cfg, u), False))
    return tuple(commands)


def fly(cfg: DeploymentConfig, u: UavState, others_m: FloatArray) -> FloatArray:
    """The velocity command of a flying UAV (clamped; filtered with the safe controller)."""
    obstacles = cfg.obstacles
    v: FloatArray = kernel.fly(
        u.position_m,
        u.heading_rad,
        steering_point(cfg, u),
        obstacles.centers_m,
        obstacles.radii_m,
        cfg.walls_m,
        others_m,
        cfg.uav.size,
        gains(cfg.behavior),
        cfg.uav.max_speed,
        cfg.clearance.limits if cfg.safe else _NO_FILTER,
    )
    return v
