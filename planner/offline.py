"""Offline mission: kinematic point-mass UAVs driven by the deployment step function.

Each step of ``simulation.dt`` seconds (0.05 s, the paper's): the vehicles report where
they are, :func:`planner.deployment.step` answers with commands, and every vehicle moves
``P <- P + V dt`` (the paper's eq. 1) with the commanded V, which the controller has
already clamped to ``uav.max_speed``. The run ends when the route is complete, the
mission has failed, or ``simulation.max_time`` has passed (a failure).

The result is a value: each UAV's path sampled every ``simulation.path_sample`` seconds
of simulated time while it flies (from its dispatch to its Occupied event, both ends
included), every event, and the smallest clearance to any obstacle's ``R + D`` over every
segment flown in one step (exact point-to-segment distances, so nothing between two
samples is missed).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from planner.clearpath import segment_distances
from planner.deployment import config_from_mission, initial_state, step
from planner.deployment_types import (
    DeploymentState,
    Event,
    EventKind,
    FloatArray,
    Observation,
    Phase,
    SearchFn,
    Status,
)
from planner.mission import Mission

ProgressFn = Callable[[DeploymentState], None]
PROGRESS_EVERY_S = 1.0  # simulated seconds between progress callbacks


@dataclass(frozen=True, slots=True, eq=False)
class SimulationResult:
    mission: Mission
    state: DeploymentState  # the final state
    events: tuple[Event, ...]
    paths_m: dict[int, FloatArray]  # uav id -> (n, 3) samples while flying
    min_clearance_m: dict[int, float]  # uav id -> min gap to R + D over its flight
    min_separation_m: float  # smallest distance between two airborne UAVs (centres)
    steps: int

    @property
    def reached_target(self) -> bool:
        return self.state.status is Status.COMPLETE

    @property
    def timed_out(self) -> bool:
        return self.state.status is Status.RUNNING


def simulate(
    mission: Mission,
    *,
    search: SearchFn | None = None,
    progress: ProgressFn | None = None,
) -> SimulationResult:
    """Fly ``mission`` offline; ``search`` replaces the PSO (tests), ``progress`` is told
    about the state once per simulated second."""
    config = config_from_mission(mission, search=search)
    dt = mission.simulation.dt
    sample_every = max(1, round(mission.simulation.path_sample / dt))
    progress_every = max(1, round(PROGRESS_EVERY_S / dt))
    max_steps = math.ceil(mission.simulation.max_time / dt)
    obstacles = mission.obstacles
    walls = obstacles.radii_m + mission.uav.size

    state = initial_state(config)
    ids = config.uav_ids
    still = np.zeros(3)
    still.setflags(write=False)
    positions = dict.fromkeys(ids, config.base_m)  # read-only arrays, replaced at each step
    velocities = dict.fromkeys(ids, still)
    paths: dict[int, list[FloatArray]] = {}
    clearance: dict[int, float] = {}
    min_sep = math.inf
    events: list[Event] = []
    was_flying: dict[int, bool] = dict.fromkeys(ids, False)
    dt_now = 0.0
    n = 0
    observed: dict[int, Observation] = {}
    while True:
        for i in ids:  # a vehicle that did not move is seen as before (no new value)
            seen = observed.get(i)
            if seen is None or seen.position_m is not positions[i] or velocities[i] is not still:
                observed[i] = Observation(i, positions[i], velocities[i])
        obs = [observed[i] for i in ids]
        state, commands, new_events = step(state, obs, dt_now)
        events.extend(new_events)
        dt_now = dt
        for u in state.uavs:
            flying = u.flying
            sample = flying and (n % sample_every == 0 or not was_flying[u.uav_id])
            landed = was_flying[u.uav_id] and not flying
            if sample or landed:
                paths.setdefault(u.uav_id, []).append(positions[u.uav_id].copy())
            was_flying[u.uav_id] = flying
        if progress is not None and n % progress_every == 0:
            progress(state)
        if state.status is not Status.RUNNING or n >= max_steps:
            break
        moving, starts, ends = [], [], []
        for cmd in commands:
            if not cmd.velocity_mps.any():
                velocities[cmd.uav_id] = still  # and it stays where it is, exactly
                continue
            start = positions[cmd.uav_id]
            end = start + cmd.velocity_mps * dt
            end.setflags(write=False)  # as the step keeps it: an Observation takes it as is
            moving.append(cmd.uav_id)
            starts.append(start[:2])
            ends.append(end[:2])
            positions[cmd.uav_id] = end
            velocities[cmd.uav_id] = cmd.velocity_mps
        if moving and len(walls):
            # exact: the closest approach of each straight step to each cylinder's axis
            gaps = segment_distances(np.array(starts), np.array(ends), obstacles.centers_m)
            for uav_id, gap in zip(moving, (gaps - walls).min(axis=1), strict=True):
                if gap < clearance.get(uav_id, math.inf):
                    clearance[uav_id] = float(gap)
        min_sep = min(min_sep, _min_separation(state, positions))
        n += 1
    if progress is not None:
        progress(state)
    if state.status is Status.RUNNING:
        # out of simulated time: an offline verdict, recorded like the step's own events
        reason = f"simulated time ran out ({mission.simulation.max_time:g} s, simulation.max_time)"
        events.append(Event.make(state.time_s, EventKind.MISSION_FAILED, None, reason=reason))
    return SimulationResult(
        mission=mission,
        state=state,
        events=tuple(events),
        paths_m={i: np.array(p) for i, p in sorted(paths.items())},
        min_clearance_m=clearance,
        min_separation_m=min_sep,
        steps=n,
    )


def _min_separation(state: DeploymentState, positions: dict[int, FloatArray]) -> float:
    airborne = [
        positions[u.uav_id].tolist()
        for u in state.uavs
        if u.phase in (Phase.ASSIGNED, Phase.EXPLORE, Phase.OCCUPIED)
    ]
    # a handful of UAVs: plain floats beat numpy's per-call cost
    return min((math.dist(a, b) for a, b in combinations(airborne, 2)), default=math.inf)
