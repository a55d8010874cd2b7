"""Live telemetry -> the planner's ``SimulationResult``, so that ``planner.report`` and
``planner.plots`` write the same report.json / report.md / pictures as ``skyrelay plan``.

What differs from the offline run is where the numbers come from:

* ``path``: each UAV's *observed* position, sampled every ``simulation.path_sample``
  seconds (0.5 s) of mission time while it flies (dispatch to Occupied, both ends);
* ``min_clearance_m``: the smallest horizontal gap to any obstacle's ``R + D`` over
  every segment between two consecutive observations of every airborne vehicle (spares
  hovering at the base included), exact point-to-segment distances as offline;
* ``min_separation_m``: between airborne UAVs, over the observations;
* the chain's nodes are where the UAVs holding them were last seen (after the chain has
  settled), not the planned points, so the link lengths are the flown ones.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from planner import DeploymentState, Event, Mission, Phase, SimulationResult, segment_distances

FloatArray = npt.NDArray[np.float64]
_AIRBORNE = (Phase.ASSIGNED, Phase.EXPLORE, Phase.OCCUPIED)
SEGMENT_BATCH = 600  # segments measured together (about 8 s of a 6-vehicle fleet)


class LiveRecorder:
    """Accumulates what the report needs, one control step at a time."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.sample_every_s = mission.simulation.path_sample
        self._walls = mission.obstacles.radii_m + mission.uav.size
        self._centers = mission.obstacles.centers_m
        self.paths: dict[int, list[FloatArray]] = {}
        self.clearance: dict[int, float] = {}
        self.min_separation_m = math.inf
        self.events: list[Event] = []
        self.steps = 0
        self._last: dict[int, FloatArray] = {}
        self._segments: list[tuple[int, FloatArray, FloatArray]] = []  # not measured yet
        self._was_flying: dict[int, bool] = {}
        self._next_sample_s = 0.0

    def record(
        self,
        state: DeploymentState,
        positions_m: dict[int, FloatArray],
        events: tuple[Event, ...] | list[Event] = (),
    ) -> None:
        """One step: the state after it, the observed positions (uav id -> point), events."""
        self.steps += 1
        self.events.extend(events)
        self._clearance(positions_m)
        t = state.time_s
        sample = t + 1e-9 >= self._next_sample_s
        if sample:
            self._next_sample_s = (math.floor(t / self.sample_every_s + 1e-9) + 1) * (
                self.sample_every_s
            )
        for u in state.uavs:
            flying = u.flying
            was = self._was_flying.get(u.uav_id, False)
            here = positions_m.get(u.uav_id, u.position_m)
            if (flying and (sample or not was)) or (was and not flying):
                self.paths.setdefault(u.uav_id, []).append(np.array(here, dtype=np.float64))
            self._was_flying[u.uav_id] = flying
        airborne = [
            positions_m.get(u.uav_id, u.position_m) for u in state.uavs if u.phase in _AIRBORNE
        ]
        if len(airborne) >= 2:
            p = np.array(airborne)
            d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
            d[np.diag_indices(len(p))] = np.inf
            self.min_separation_m = min(self.min_separation_m, float(d.min()))

    def _clearance(self, positions_m: dict[int, FloatArray]) -> None:
        if len(self._walls):
            for i, p in positions_m.items():
                last = self._last.get(i)
                if last is not None:
                    self._segments.append((i, last[:2], p[:2]))
            if len(self._segments) >= SEGMENT_BATCH:
                self._measure()
        for i, p in positions_m.items():
            self._last[i] = np.array(p, dtype=np.float64)

    def _measure(self) -> None:
        """The queued segments' smallest gaps to the obstacles' walls, in one numpy call."""
        if not self._segments:
            return
        ids = [i for i, _, _ in self._segments]
        starts = np.array([a for _, a, _ in self._segments])
        ends = np.array([b for _, _, b in self._segments])
        self._segments.clear()
        gaps = (segment_distances(starts, ends, self._centers) - self._walls).min(axis=1)
        for uav_id, gap in zip(ids, gaps.tolist(), strict=True):
            if gap < self.clearance.get(uav_id, math.inf):
                self.clearance[uav_id] = float(gap)

    def result(
        self, state: DeploymentState, actual_m: dict[int, FloatArray] | None = None
    ) -> SimulationResult:
        """The run as a SimulationResult; ``actual_m`` (uav id -> point) replaces the
        planned node of each UAV holding one."""
        self._measure()
        final = state
        if actual_m:
            nodes = tuple(
                _frozen(actual_m[owner]) if owner is not None and owner in actual_m else node
                for owner, node in zip(state.node_owner, state.nodes_m, strict=True)
            )
            final = replace(state, nodes_m=nodes)
        return SimulationResult(
            mission=self.mission,
            state=final,
            events=tuple(self.events),
            paths_m={i: np.array(p) for i, p in sorted(self.paths.items())},
            min_clearance_m=dict(self.clearance),
            min_separation_m=self.min_separation_m,
            steps=self.steps,
        )


def _frozen(point: FloatArray) -> FloatArray:
    p = np.array(point, dtype=np.float64).reshape(3)
    p.setflags(write=False)
    return p
