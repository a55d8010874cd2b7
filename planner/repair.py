"""Chain repair geometry: where a replacement holds when the lost UAV may still be there.

Not in the paper (its UAVs are never lost). A relay can be lost while it still flies: its
radio failed, or the ground station gave up on it; its own failsafe then holds it where
it was for a while, climbs and flies it home. A replacement sent to *exactly* the lost
node would fly into it. So when the lost UAV's last known position is airborne (more
than S above the ground) and within ``2 (2 D + S / 2)`` (twice the separation the
clearance filter keeps) of the node, the replacement holds at an offset point instead:

* the candidates lie 1.1 and 1.5 times that far from the node, first sideways
  (horizontal, perpendicular to the line from the node to the base, where the lost UAV's
  return-to-launch flies, left then right), then straight up, then towards the chord of
  its two neighbours (which shortens both links when the chain bends there), then down;
* a candidate is pulled back to within R_C of the previous node (as the executor's
  stations are), and must keep the next node within the radio's reach less a metre (so
  that the UAVs beyond it are regained through it), stay inside the altitude band and
  outside every obstacle's planning radius, and keep the separation from the lost UAV;
* the first that passes is the new node; when none does, the node itself, no longer kept
  clear of the lost UAV (its failsafe takes it away: PX4 holds ``COM_DL_LOSS_T +
  COM_FAIL_ACT_T`` = 15 s, ArduCopter ``FS_GCS_TIMEOUT`` = 5 s, and a replacement needs
  longer than that to arrive). A lost UAV known to be down (it disarmed) is no hazard.

A lost UAV whose last position is kept clear is a *hazard*: every flying UAV keeps its
separation from that position (:mod:`planner.flight`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from planner.clearpath import Route
from planner.deployment_step import StepContext, clear_leg
from planner.deployment_types import (
    DeploymentConfig,
    EventKind,
    FloatArray,
    Leg,
    Phase,
    Status,
    Task,
    UavState,
    Watchdog,
    evolve,
    frozen_point,
)
from planner.geo import pulled_within

Dispatch = Callable[[StepContext, Task, int], None]

REGAIN_MARGIN_M = 1.0  # the next node within the radio's reach less this
OFFSET_SCALES = (1.1, 1.5)  # candidates this many times the clearance from the node


def separation_m(cfg: DeploymentConfig) -> float:
    """What the clearance filter keeps between two UAVs (centres)."""
    return float(cfg.clearance.separation_m)


def airborne(cfg: DeploymentConfig, position_m: FloatArray) -> bool:
    """More than S above the ground: a lost UAV there may still fly."""
    ground = cfg.terrain.height_at_point(float(position_m[0]), float(position_m[1]))
    return float(position_m[2]) - ground > cfg.uav.safe_distance


def replacement_node(
    cfg: DeploymentConfig,
    node_m: FloatArray,
    previous_m: FloatArray,
    next_m: FloatArray | None,
    lost_m: FloatArray,
) -> tuple[FloatArray, bool]:
    """(where the replacement holds, whether the lost UAV's position is to be kept clear)."""
    clear = 2.0 * separation_m(cfg)
    if not airborne(cfg, lost_m) or float(np.linalg.norm(lost_m - node_m)) >= clear:
        return node_m, airborne(cfg, lost_m)
    for c in _candidates(cfg, node_m, previous_m, next_m, clear):
        if _fits(cfg, c, previous=previous_m, nxt=next_m, lost=lost_m, clear_m=clear):
            return frozen_point(c, "replacement node"), True
    return node_m, False


def _candidates(
    cfg: DeploymentConfig,
    node: FloatArray,
    previous: FloatArray,
    nxt: FloatArray | None,
    distance_m: float,
) -> list[FloatArray]:
    home = cfg.base_m - node
    h = float(np.hypot(home[0], home[1]))
    side = np.array([-home[1] / h, home[0] / h, 0.0]) if h > 0 else np.array([1.0, 0.0, 0.0])
    directions = [side, -side, np.array([0.0, 0.0, 1.0])]
    if nxt is not None:
        chord = 0.5 * (previous + nxt) - node
        n = float(np.linalg.norm(chord))
        if n > 1e-6:
            directions.append(chord / n)
    directions.append(np.array([0.0, 0.0, -1.0]))
    out = []
    for d in directions:
        for scale in OFFSET_SCALES:  # the pull below may bring it back nearer the node
            # within R_C of the previous node, as the executor's stations are
            out.append(pulled_within(node + scale * distance_m * d, previous, cfg.uav.comm_range))
    return out


def _fits(
    cfg: DeploymentConfig,
    c: FloatArray,
    *,
    previous: FloatArray,
    nxt: FloatArray | None,
    lost: FloatArray,
    clear_m: float,
) -> bool:
    reach = cfg.uav.comm_range + cfg.radio.range_margin_m - REGAIN_MARGIN_M
    if nxt is not None and float(np.linalg.norm(c - nxt)) > reach:
        return False
    if float(np.linalg.norm(c - lost)) < clear_m - 1e-6:
        return False
    ground = cfg.terrain.height_at_point(float(c[0]), float(c[1]))
    low, high = cfg.uav.altitude
    if not low <= float(c[2]) - ground <= high:
        return False
    centers = cfg.obstacles.centers_m
    if len(centers):
        gaps = np.hypot(centers[:, 0] - c[0], centers[:, 1] - c[1]) - cfg.plan_radii_m
        if np.any(gaps < 0):
            return False
    return float(np.linalg.norm(c - previous)) <= cfg.uav.comm_range + 1e-6


def lose(ctx: StepContext, u: UavState, dispatch: Dispatch, *, flying: bool = True) -> None:
    """``u`` is lost for good: if it held a node, or flew to take one over, a spare goes
    there (``dispatch(ctx, Task.REPLACE, index)``), to an offset point if ``u`` may still
    hover at the node (``flying=False``: it cannot)."""
    ctx.emit(EventKind.UAV_LOST, u.uav_id, phase=u.phase.value, chain_index=u.chain_index)
    index = u.chain_index
    holds = 1 <= index <= len(ctx.owner) and ctx.owner[index - 1] == u.uav_id
    replacing = u.phase is Phase.ASSIGNED and u.task is Task.REPLACE
    hazard = flying and airborne(ctx.cfg, u.position_m)
    ctx.set_phase(u, Phase.LOST, leg=Leg.HOLD, route=None, hazard=hazard)
    if holds or replacing:
        if holds:
            ctx.owner[index - 1] = None
            offset_node(ctx, index, ctx.uavs[u.uav_id])
        if ctx.status is Status.COMPLETE:
            ctx.status = Status.RUNNING  # the route is broken until the node is manned again
        dispatch(ctx, Task.REPLACE, index)


def offset_node(ctx: StepContext, index: int, lost: UavState) -> None:
    """Move node ``index`` away from where its lost UAV may still hover (planner.repair)."""
    cfg = ctx.cfg
    node = ctx.nodes[index - 1]
    previous = ctx.node(index - 1)
    nxt = ctx.nodes[index] if index < len(ctx.nodes) else None
    if not lost.hazard:
        return  # it cannot be there any more (it disarmed, or lies on the ground)
    new, hazard = replacement_node(cfg, node, previous, nxt, lost.position_m)
    ctx.uavs[lost.uav_id] = evolve(lost, hazard=hazard)
    if new is node:
        return
    ctx.nodes[index - 1] = new
    ctx.legs[index - 1] = clear_leg(cfg, previous, new)
    if nxt is not None:
        ctx.legs[index] = clear_leg(cfg, new, nxt)


def return_to_node(ctx: StepContext, u: UavState, away_m: float) -> None:
    """A relay heard again away from its node (a failsafe flew it off): back to the node."""
    node = u.node_m
    assert node is not None
    ctx.emit(EventKind.NODE_LEFT, u.uav_id, chain_index=u.chain_index, away_m=away_m)
    u = ctx.set_phase(
        u, Phase.ASSIGNED, task=Task.REPLACE, returning=True, watchdog=Watchdog(since_s=ctx.t)
    )
    route = None
    if ctx.cfg.safe:
        route = Route.through(clear_leg(ctx.cfg, u.position_m, node))
    goal = route.end_m if route is not None else node
    ctx.uavs[u.uav_id] = evolve(
        u, leg=Leg.TRANSIT, goal_m=goal, route=route, route_s=0.0, vias=(node,), via_index=0
    )
