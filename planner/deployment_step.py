"""The deployment step's scratchpad, and what several parts of the step share.

``StepContext`` holds one step's mutable copy of the state (what leaves ``step`` is
immutable again, :meth:`StepContext.freeze`); ``update_status`` says when the chain is
complete; ``clear_leg`` is a node-to-node leg around the obstacles.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from planner.clearpath import plan_clear_path
from planner.deployment_types import (
    DeploymentConfig,
    DeploymentState,
    Event,
    EventKind,
    FloatArray,
    Phase,
    SearchAnswer,
    SearchRequest,
    Status,
    UavState,
    evolve,
    same_point,
)


class SearchNeeded(Exception):  # noqa: N818 - a control-flow signal inside the step
    """The step reached a search it has no answer for: the driver runs it and steps again."""

    def __init__(self, request: SearchRequest) -> None:
        super().__init__(f"search {request.k} of UAV {request.uav_id}")
        self.request = request


class StepContext:
    """The mutable scratchpad of one step; what leaves ``step`` is immutable."""

    def __init__(
        self,
        state: DeploymentState,
        time_s: float,
        answers: Mapping[tuple[int, int], SearchAnswer] | None = None,
    ) -> None:
        self.cfg = state.config
        self.answers = answers or {}  # (uav_id, k) -> the driver's result of that search
        self.t = time_s
        self.uavs = {u.uav_id: u for u in state.uavs}
        self.nodes = list(state.nodes_m)
        self.owner = list(state.node_owner)
        self.legs = list(state.legs)
        self.status = state.status
        self.reason = state.reason
        self.complete_s = state.complete_s
        self.events: list[Event] = []

    def emit(self, kind: EventKind, uav_id: int | None, **data: object) -> None:
        self.events.append(Event.make(self.t, kind, uav_id, **data))

    def node(self, index: int) -> FloatArray:
        return self.cfg.base_m if index == 0 else self.nodes[index - 1]

    def set_phase(self, u: UavState, phase: Phase, **changes: object) -> UavState:
        if phase is not u.phase:
            self.emit(EventKind.PHASE, u.uav_id, **{"from": u.phase.value, "to": phase.value})
        new = evolve(u, phase=phase, **changes)
        self.uavs[u.uav_id] = new
        return new

    def fail(self, reason: str, uav_id: int | None = None) -> None:
        if self.status is not Status.FAILED:
            self.status, self.reason = Status.FAILED, reason
            self.emit(EventKind.MISSION_FAILED, uav_id, reason=reason)

    def freeze(self, state: DeploymentState) -> DeploymentState:
        return evolve(
            state,
            time_s=self.t,
            uavs=tuple(self.uavs[i] for i in self.cfg.uav_ids),
            nodes_m=tuple(self.nodes),
            node_owner=tuple(self.owner),
            legs=tuple(self.legs),
            status=self.status,
            reason=self.reason,
            complete_s=self.complete_s,
        )


def update_status(ctx: StepContext, uav_id: int | None) -> None:
    """Complete while the chain reaches the destination, every node held by an Occupied
    UAV in contact; running again when that stops being so."""
    if ctx.status is Status.FAILED:
        return
    ready = (
        bool(ctx.nodes)
        and same_point(ctx.nodes[-1], ctx.cfg.target_m)
        and all(
            o is not None and ctx.uavs[o].phase is Phase.OCCUPIED and ctx.uavs[o].contact
            for o in ctx.owner
        )
    )
    if ready and ctx.status is Status.RUNNING:
        ctx.status = Status.COMPLETE
        if ctx.complete_s is None:
            ctx.complete_s = ctx.t
        ctx.emit(EventKind.MISSION_COMPLETE, uav_id, nodes=len(ctx.nodes))
    elif not ready and ctx.status is Status.COMPLETE:
        ctx.status = Status.RUNNING


def clear_leg(cfg: DeploymentConfig, a: FloatArray, b: FloatArray) -> FloatArray:
    path = plan_clear_path(a, b, cfg.obstacles.centers_m, cfg.plan_radii_m) if cfg.safe else None
    leg = path if path is not None else np.stack([a, b])
    leg.setflags(write=False)
    return leg
