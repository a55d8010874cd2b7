"""Sequential relay deployment as a pure step function (the paper's Sec. V, Algorithm 2).

``step(state, observations, dt) -> (state, commands, events)`` advances the mission by
``dt`` seconds: the observations say where the vehicles are *now* (``state.time_s + dt``),
the commands say what each should do until the next step, the events record what
happened. No clock, socket, file or hidden random state: each PSO search draws from
``np.random.default_rng([seed, uav_id, k])`` for the UAV's k-th search, so a mission is a
function of its seed and its observations.

The strategy (SUMMARY.md, "Method" and "Reference-code details"):

* every UAV starts **Unassigned**, hovering at the base station; the first is dispatched
  at once, each next one when the previous becomes Occupied away from the destination;
* **Assigned**: it flies along the chain to the last node (passing nodes within
  ``node_tolerance``);
* **Explore**: from the last node, PSO picks the next point within R_S (reached within
  ``waypoint_tolerance``), again and again while the point is closer than ``R_C -
  explore_margin`` to the previous node; when the destination is within R_S (and within
  R_C of the previous node, so that the link holds) it is the next point instead;
* **Occupied**: it hovers at its node; the route is complete when that is the destination.

The fleet is ``uav.count``: when it runs out first, the mission fails. A search with no
feasible point, a UAV that explores too long, a vehicle that makes no progress
(watchdog) or one the live link marks unavailable are events with a bounded recovery.

Repair (live runs; not in the paper): a UAV marked unavailable is lost for good. If it
held a node -- or was flying to take one over -- a spare is dispatched to that node
(task replace), at an offset from it when the lost UAV may still hover there
(:mod:`planner.repair`), and the chain is complete again once every node is held. A UAV
*out of contact* (cut off beyond the break) keeps its state with its clocks stopped; once
heard again, a relay found more than ``node_tolerance`` from its node flies back to it
(Assigned, task replace, then Occupied again). The chain is complete only while every
node's UAV is Occupied and in contact.

Controllers (``behavior.controller``): ``"paper"`` is the paper's behaviour sum, flying
straight at each node and point. ``"safe"`` follows planned clear paths by pursuit --
the chain's legs between nodes for the transit, passing 10 m (S) above hovering
relays -- and passes the behaviour sum through :mod:`planner.safety`'s clearance filter,
so that no step enters any obstacle's R + D (SUMMARY.md item 7). The flight logic lives
in :mod:`planner.flight`; this module is the state machine.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from planner.behaviours import heading_of
from planner.clearpath import Route, plan_clear_path
from planner.deployment_config import (
    MAX_TRIPS_PER_LEG,
    PASS_ABOVE_FRACTION,
    PLAN_GAP_FRACTION,
    SEARCH_BUDGET_FACTOR,
    WATCHDOG_PROGRESS_M,
    WATCHDOG_WINDOW_S,
    config_from_mission,
    run_search,
)
from planner.deployment_config import tup as _tup
from planner.deployment_step import SearchNeeded, StepContext, update_status
from planner.deployment_types import (
    Command,
    DeploymentConfig,
    DeploymentState,
    Event,
    EventKind,
    FloatArray,
    Leg,
    Observation,
    Phase,
    SearchAnswer,
    SearchRequest,
    Status,
    Task,
    UavState,
    Watchdog,
    evolve,
    frozen_point,
    same_point,
)
from planner.flight import commands_for, remaining_m, update_progress
from planner.repair import lose, return_to_node

__all__ = [
    "MAX_TRIPS_PER_LEG",
    "WATCHDOG_WINDOW_S",
    "config_from_mission",
    "initial_state",
    "step",
]


def initial_state(config: DeploymentConfig) -> DeploymentState:
    """Every UAV Unassigned, hovering at the base station, at time 0."""
    uavs = tuple(
        UavState(uav_id=i, phase=Phase.UNASSIGNED, position_m=config.base_m, goal_m=config.base_m)
        for i in config.uav_ids
    )
    return DeploymentState(config=config, time_s=0.0, uavs=uavs)


StepResult = tuple[DeploymentState, tuple[Command, ...], tuple[Event, ...]]


def step(state: DeploymentState, observations: Sequence[Observation], dt: float) -> StepResult:
    """Advance the deployment by ``dt`` s to the time of ``observations``, running any
    PSO search it needs here (the offline simulator's driver; see :func:`step_or_search`).

    A UAV without an observation keeps its last known position (telemetry is irregular);
    ``available=False`` marks it lost for good.
    """
    answers: dict[tuple[int, int], SearchAnswer] = {}
    while True:
        result = step_or_search(state, observations, dt, answers)
        if not isinstance(result, SearchRequest):
            return result
        answers[result.key] = answer_search(state.config, result)


def answer_search(cfg: DeploymentConfig, request: SearchRequest) -> SearchAnswer:
    """Run a search the step asked for (pure, and slow: the live driver runs it off its
    event loop)."""
    return run_search(cfg, request.uav_id, request.k, request.origin_m, request.previous_m)


def step_or_search(
    state: DeploymentState,
    observations: Sequence[Observation],
    dt: float,
    answers: Mapping[tuple[int, int], SearchAnswer] | None = None,
) -> StepResult | SearchRequest:
    """:func:`step` without its slow part: the step's result, or the first PSO search it
    needs that ``answers`` does not hold. Stepping again with that search's answer added
    goes on from there (the step is pure: it gets as far again, then takes the answer)."""
    if not (dt >= 0.0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a finite number >= 0, got {dt}")
    try:
        return _step(StepContext(state, state.time_s + dt, answers), state, observations)
    except SearchNeeded as need:
        return need.request


def _step(
    ctx: StepContext, state: DeploymentState, observations: Sequence[Observation]
) -> StepResult:
    _observe(ctx, observations)
    if ctx.status is not Status.FAILED:
        for uav_id in ctx.cfg.uav_ids:
            if ctx.uavs[uav_id].flying:
                _advance(ctx, ctx.uavs[uav_id])
        flying = {i for i in ctx.cfg.uav_ids if ctx.uavs[i].flying}
        _dispatch(ctx)
        for uav_id in ctx.cfg.uav_ids:  # a UAV sent now may already be where it must go
            if ctx.uavs[uav_id].flying and uav_id not in flying and ctx.status is Status.RUNNING:
                _advance(ctx, ctx.uavs[uav_id])
        update_status(ctx, None)  # a relay out of contact breaks the chain, and back mends it
    new_state = ctx.freeze(state)
    return new_state, commands_for(new_state), tuple(ctx.events)


def _observe(ctx: StepContext, observations: Sequence[Observation]) -> None:
    for obs in observations:
        u = ctx.uavs.get(obs.uav_id)
        if u is None:
            continue
        if u.phase is Phase.LOST:  # still heard, or its last known position: a hazard
            if not same_point(obs.position_m, u.position_m):
                ctx.uavs[u.uav_id] = evolve(u, position_m=obs.position_m)
            continue
        if not obs.available:
            lose(ctx, evolve(u, position_m=obs.position_m), _dispatch_one, flying=obs.flying)
            continue
        if not obs.contact:  # cut off: its last known state stays as it is
            if u.contact:
                ctx.uavs[u.uav_id] = evolve(u, contact=False)
            continue
        heading = heading_of(obs.velocity_mps, u.heading_rad)
        regained = not u.contact
        if heading != u.heading_rad or regained or not same_point(obs.position_m, u.position_m):
            u = evolve(u, position_m=obs.position_m, heading_rad=heading, contact=True)
            ctx.uavs[u.uav_id] = u
        if regained and u.phase is Phase.OCCUPIED and u.node_m is not None:
            # its failsafe may have flown it off while nobody could reach it
            away = float(np.linalg.norm(u.position_m - u.node_m))
            if away > ctx.cfg.deployment.node_tolerance and ctx.status is not Status.FAILED:
                return_to_node(ctx, u, away)


def _dispatch(ctx: StepContext) -> None:
    """Send the next UAV when no one is building the chain and it is not finished."""
    if ctx.status is not Status.RUNNING:
        return
    building = any(u.flying and u.task is Task.EXTEND for u in ctx.uavs.values())
    done = bool(ctx.nodes) and same_point(ctx.nodes[-1], ctx.cfg.target_m)
    if not building and not done:
        _dispatch_one(ctx, Task.EXTEND, len(ctx.nodes) + 1)


def _dispatch_one(ctx: StepContext, task: Task, index: int) -> None:
    spare = next(
        (ctx.uavs[i] for i in ctx.cfg.uav_ids if ctx.uavs[i].phase is Phase.UNASSIGNED), None
    )
    if spare is None:
        used = sum(u.phase is not Phase.UNASSIGNED for u in ctx.uavs.values())
        what = "the destination is not reached" if task is Task.EXTEND else f"node {index} is lost"
        ctx.fail(f"fleet exhausted: all {used} UAVs of [uav] count are in use and {what}")
        return
    ctx.emit(EventKind.DISPATCHED, spare.uav_id, task=task.value, chain_index=index)
    u = ctx.set_phase(
        spare,
        Phase.ASSIGNED,
        task=task,
        chain_index=index,
        dispatched_s=ctx.t,
        watchdog=Watchdog(since_s=ctx.t),
    )
    _start_transit(ctx, u)


def _transit_target(ctx: StepContext, u: UavState) -> int:
    """The node a dispatched UAV flies to: the last one (extend) or the lost one (replace)."""
    return u.chain_index - 1 if u.task is Task.EXTEND else u.chain_index


def _start_transit(ctx: StepContext, u: UavState) -> None:
    cfg = ctx.cfg
    last = _transit_target(ctx, u)
    vias = tuple(ctx.node(j) for j in range(1, last + 1)) or (cfg.base_m,)
    route = None
    if cfg.safe:
        lift = np.array([0.0, 0.0, PASS_ABOVE_FRACTION * cfg.uav.safe_distance])
        points = [u.position_m]
        for j in range(1, last + 1):
            leg = ctx.legs[j - 1]
            # hovering relays are passed above; a lost node's place is flown to exactly
            end_lift = lift if (j < last or u.task is Task.EXTEND) else 0.0 * lift
            points.extend(leg[1:-1])
            points.append(leg[-1] + end_lift)
        route = Route.through(points)
    goal = route.end_m if route is not None else vias[-1]
    ctx.uavs[u.uav_id] = evolve(
        u, leg=Leg.TRANSIT, goal_m=goal, route=route, route_s=0.0, vias=vias, via_index=0
    )


def _advance(ctx: StepContext, u: UavState) -> None:
    """One flying UAV: progress, watchdog, arrivals and the decisions they trigger."""
    cfg = ctx.cfg
    if not u.contact:  # nothing is known of it now: no decision, and no watchdog either
        ctx.uavs[u.uav_id] = evolve(u, watchdog=evolve(u.watchdog, since_s=ctx.t))
        return
    u = update_progress(cfg, u)
    ctx.uavs[u.uav_id] = u
    assert u.goal_m is not None
    gap = float(np.linalg.norm(u.position_m - u.goal_m))
    if u.leg is Leg.TRANSIT:
        tol = (
            cfg.deployment.waypoint_tolerance
            if u.task is Task.REPLACE
            else cfg.deployment.node_tolerance
        )
        if gap < tol:
            _arrive_transit(ctx, u)
            return
    elif gap < u.arrive_tol_m:
        ctx.emit(EventKind.WAYPOINT, u.uav_id, point_m=_tup(u.goal_m), leg=u.leg.value)
        if u.leg is Leg.DESTINATION:
            _occupy(ctx, u, cfg.target_m, reached_destination=True)
        else:
            _decide_next(ctx, u, u.goal_m)
        return
    _watch(ctx, ctx.uavs[u.uav_id])


def _arrive_transit(ctx: StepContext, u: UavState) -> None:
    if u.task is Task.REPLACE:
        _occupy(ctx, u, ctx.node(u.chain_index))
        return
    u = ctx.set_phase(u, Phase.EXPLORE, explore_s=ctx.t)
    _decide_next(ctx, u, ctx.node(u.chain_index - 1))


def _decide_next(ctx: StepContext, u: UavState, origin: FloatArray) -> None:
    """At a reached point: go to the destination, settle here, or search the next point."""
    cfg = ctx.cfg
    R_C, R_S = cfg.uav.comm_range, cfg.uav.sense_range
    previous = ctx.node(u.chain_index - 1)
    u = evolve(u, search_origin_m=origin)
    ctx.uavs[u.uav_id] = u
    to_target = float(np.linalg.norm(cfg.target_m - origin))
    link_to_target = float(np.linalg.norm(cfg.target_m - previous))
    if to_target <= R_S and link_to_target <= R_C:
        _fly_to(ctx, u, cfg.target_m, Leg.DESTINATION)
        ctx.uavs[u.uav_id] = evolve(
            ctx.uavs[u.uav_id], temporary_goals=(*u.temporary_goals, cfg.target_m)
        )
        return
    link = float(np.linalg.norm(origin - previous))
    if link >= R_C - cfg.deployment.explore_margin:
        _occupy(ctx, u, origin)
        return
    budget = SEARCH_BUDGET_FACTOR * math.ceil(R_C / R_S)
    if u.searches >= budget:
        ctx.emit(EventKind.SEARCH_LIMIT, u.uav_id, searches=u.searches, link_m=link)
        _settle_or_fail(ctx, u, origin, link, f"UAV {u.uav_id} explored {budget} points")
        return
    best = _search(ctx, u, origin, previous)
    if best is None:
        _settle_or_fail(ctx, u, origin, link, f"no feasible point from {_fmt(origin)}")
        return
    u = ctx.uavs[u.uav_id]
    ctx.uavs[u.uav_id] = evolve(u, temporary_goals=(*u.temporary_goals, best))
    _fly_to(ctx, ctx.uavs[u.uav_id], best, Leg.EXPLORE)


def _settle_or_fail(
    ctx: StepContext, u: UavState, origin: FloatArray, link: float, why: str
) -> None:
    """A UAV that cannot go on holds where it is if that extends the chain at all."""
    if link > ctx.cfg.deployment.waypoint_tolerance:
        _occupy(ctx, u, origin)
    else:
        ctx.fail(f"{why}; the chain cannot be extended beyond node {u.chain_index - 1}", u.uav_id)


def _search(
    ctx: StepContext, u: UavState, origin: FloatArray, previous: FloatArray
) -> FloatArray | None:
    k = u.searches + 1
    answer = ctx.answers.get((u.uav_id, k))
    if answer is None:
        raise SearchNeeded(SearchRequest(u.uav_id, k, origin, previous))
    ctx.uavs[u.uav_id] = evolve(u, searches=k)
    best, kind, data = answer
    ctx.emit(kind, u.uav_id, **data)
    return best


def _fly_to(ctx: StepContext, u: UavState, goal: FloatArray, leg: Leg) -> None:
    cfg = ctx.cfg
    route = None
    if cfg.safe:
        path = plan_clear_path(u.position_m, goal, cfg.obstacles.centers_m, cfg.plan_radii_m)
        route = Route.through(path if path is not None else np.stack([u.position_m, goal]))
    # A point next to a hovering relay (PSO does not know where the relays are) cannot be
    # reached: the relay's adr push balances m2g at up to b_adr + 2 D from it. Arrival
    # is then within the tolerance of that reach (the next search still starts from the
    # point itself), instead of a watchdog trip.
    tol = cfg.deployment.waypoint_tolerance
    reach = cfg.behavior.b_adr + 2.0 * cfg.uav.size
    for other in ctx.uavs.values():
        if other.phase is Phase.OCCUPIED and other.uav_id != u.uav_id:
            d = float(np.linalg.norm(goal - other.position_m))
            tol = max(tol, cfg.deployment.waypoint_tolerance + reach - d)
    ctx.uavs[u.uav_id] = evolve(
        u,
        leg=leg,
        goal_m=goal,
        route=route,
        route_s=0.0,
        vias=(goal,),
        via_index=0,
        watchdog=Watchdog(since_s=ctx.t),
        arrive_tol_m=tol,
    )


def _occupy(
    ctx: StepContext, u: UavState, node: FloatArray, *, reached_destination: bool = False
) -> None:
    cfg = ctx.cfg
    node = frozen_point(node, "node")
    index = u.chain_index
    if u.task is Task.EXTEND:
        previous = ctx.node(index - 1)
        path = None
        if cfg.safe:
            path = plan_clear_path(previous, node, cfg.obstacles.centers_m, cfg.plan_radii_m)
        leg = path if path is not None else np.stack([previous, node])
        leg.setflags(write=False)
        ctx.nodes.append(node)
        ctx.owner.append(u.uav_id)
        ctx.legs.append(leg)
    else:
        ctx.owner[index - 1] = u.uav_id
    back = u.returning and u.occupied_s is not None  # its own node again: times unchanged
    ctx.set_phase(
        u,
        Phase.OCCUPIED,
        leg=Leg.HOLD,
        goal_m=node,
        node_m=node,
        route=None,
        occupied_s=u.occupied_s if back else ctx.t,
        reached_destination=reached_destination or u.reached_destination,
        returning=False,
    )
    previous_m = ctx.node(index - 1)
    ctx.emit(
        EventKind.NODE_OCCUPIED,
        u.uav_id,
        chain_index=index,
        node_m=_tup(node),
        link_m=float(np.linalg.norm(node - previous_m)),
        destination=bool(reached_destination),
    )
    update_status(ctx, u.uav_id)


def _watch(ctx: StepContext, u: UavState) -> None:
    """No-progress watchdog: a trap becomes an event and a recovery, never an endless orbit."""
    left = remaining_m(u)
    w = u.watchdog
    if left < w.best_m - WATCHDOG_PROGRESS_M:
        ctx.uavs[u.uav_id] = evolve(u, watchdog=Watchdog(left, ctx.t, w.trips))
        return
    if ctx.t - w.since_s <= WATCHDOG_WINDOW_S:
        return
    trips = w.trips + 1
    ctx.emit(
        EventKind.WATCHDOG,
        u.uav_id,
        leg=u.leg.value,
        trips=trips,
        position_m=_tup(u.position_m),
        remaining_m=left,
    )
    u = evolve(u, watchdog=Watchdog(left, ctx.t, trips), watchdog_trips=u.watchdog_trips + 1)
    ctx.uavs[u.uav_id] = u
    if trips <= MAX_TRIPS_PER_LEG:
        _recover(ctx, u)
        return
    here = frozen_point(u.position_m)
    if u.leg is Leg.EXPLORE and u.abandoned == 0:
        # give the point up once: search again from where the UAV is (a clear position)
        u = evolve(u, abandoned=1, watchdog=Watchdog(since_s=ctx.t))
        ctx.uavs[u.uav_id] = u
        _decide_next(ctx, u, here)
        return
    why = f"UAV {u.uav_id} is trapped on its {u.leg.value} leg near {_fmt(here)}"
    if u.leg is Leg.TRANSIT:
        ctx.fail(why, u.uav_id)
        return
    link = float(np.linalg.norm(here - ctx.node(u.chain_index - 1)))
    if link <= ctx.cfg.uav.comm_range:
        _settle_or_fail(ctx, u, here, link, why)
    else:
        ctx.fail(why, u.uav_id)


def _recover(ctx: StepContext, u: UavState) -> None:
    """Re-plan the rest of the leg from where the UAV is, with a wider berth each time."""
    cfg = ctx.cfg
    assert u.goal_m is not None
    extra = (u.watchdog.trips - 1) * cfg.uav.safe_distance * PLAN_GAP_FRACTION
    path = plan_clear_path(
        u.position_m, u.goal_m, cfg.obstacles.centers_m, cfg.plan_radii_m + extra
    )
    if path is None:
        path = plan_clear_path(u.position_m, u.goal_m, cfg.obstacles.centers_m, cfg.plan_radii_m)
    if path is None:
        path = np.stack([u.position_m, u.goal_m])
    ctx.uavs[u.uav_id] = evolve(
        u, route=Route.through(path), route_s=0.0, vias=(u.goal_m,), via_index=0
    )


def _fmt(point: FloatArray) -> str:
    return f"({point[0]:.1f}, {point[1]:.1f}, {point[2]:.1f})"
