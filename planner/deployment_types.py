"""Values that cross the deployment step function: observations in, commands and events
out, and the (immutable) state carried from one step to the next.

The live ground station builds :class:`Observation` values from MAVLink telemetry (at
irregular intervals, with GPS noise, marking a vehicle it lost as unavailable and one cut
off beyond a broken chain as out of contact) and turns
each :class:`Command` into setpoints: ``velocity_mps`` as a velocity setpoint, or
``goal_m`` as a position target, ``hold`` meaning "keep station there". The offline
simulator integrates the same commands kinematically. Positions are ``[x, y, z_amsl]``
in the mission frame (ENU), velocities in m/s in the same axes.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from planner.clearpath import Route
from planner.obstacles import Obstacles
from planner.params import BehaviorParams, DeploymentParams, PsoParams, RadioParams, UavParams
from planner.safety import ClearanceFilter
from planner.terrain import Terrain

FloatArray = npt.NDArray[np.float64]
SearchFn = Callable[[Any, np.random.Generator], Any]  # (SearchProblem, rng) -> PsoResult


_F64 = np.dtype(np.float64)


def frozen_point(value: npt.ArrayLike, name: str = "point") -> FloatArray:
    """A read-only (3,) float array; raises ValueError naming ``name`` otherwise."""
    # this runs for every vehicle at every step: the checks are the cheapest ones numpy has
    if (
        type(value) is np.ndarray
        and value.dtype is _F64
        and value.shape == (3,)
        and not value.flags.writeable
    ):
        point = value  # already one of ours (the common case): no copy
    else:
        point = np.array(value, dtype=np.float64).reshape(-1)
        point.setflags(write=False)
        if point.shape != (3,):
            raise ValueError(f"{name} must be a finite [x, y, z] triple, got {value!r}")
    x, y, z = point.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be a finite [x, y, z] triple, got {value!r}")
    return point


def same_point(a: FloatArray, b: FloatArray) -> bool:
    """``np.array_equal`` for two (3,) points, at a fraction of its cost (every step)."""
    return a is b or a.tolist() == b.tolist()


def evolve(obj: _D, **changes: Any) -> _D:
    """``dataclasses.replace`` for the step's frozen state classes (no ``__post_init__``, every
    field in ``__init__``), without its per-call introspection: a third of its cost, and
    the step replaces a few UAV states per vehicle per step."""
    make = _EVOLVERS.get(type(obj))
    if make is None:
        make = _EVOLVERS[type(obj)] = _evolver(type(obj))
    return make(obj, changes)  # type: ignore[no-any-return]


_D = TypeVar("_D")
_EVOLVERS: dict[type, Callable[[Any, dict[str, Any]], Any]] = {}


def _evolver(cls: type) -> Callable[[Any, dict[str, Any]], Any]:
    if hasattr(cls, "__post_init__") or not all(f.init for f in fields(cls)):
        # it would skip the checks or the derived fields: dataclasses.replace is for those
        raise TypeError(f"evolve() is for plain state classes; {cls.__name__} has a __post_init__")
    names = tuple(f.name for f in fields(cls))
    known = frozenset(names)

    def make(obj: Any, changes: dict[str, Any]) -> Any:
        if not known.issuperset(changes):
            unknown = ", ".join(sorted(set(changes) - known))
            raise TypeError(f"{cls.__name__} has no field {unknown}")
        new: Any = object.__new__(cls)
        for name in names:
            object.__setattr__(new, name, changes[name] if name in changes else getattr(obj, name))
        return new

    return make


class Phase(enum.StrEnum):
    """The paper's four states (Algorithm 2), plus LOST for a vehicle the link gave up on."""

    UNASSIGNED = "unassigned"
    ASSIGNED = "assigned"
    EXPLORE = "explore"
    OCCUPIED = "occupied"
    LOST = "lost"


class Leg(enum.StrEnum):
    """What a flying UAV is doing right now."""

    HOLD = "hold"  # station keeping (base or node)
    TRANSIT = "transit"  # Assigned: along the chain to the last node
    EXPLORE = "explore"  # Explore: to a point found by PSO
    DESTINATION = "destination"  # Explore: to the destination itself


class Task(enum.StrEnum):
    EXTEND = "extend"  # build the next node of the chain
    REPLACE = "replace"  # take over the node of a lost UAV


class Status(enum.StrEnum):
    RUNNING = "running"
    COMPLETE = "complete"
    FAILED = "failed"


class EventKind(enum.StrEnum):
    DISPATCHED = "dispatched"
    PHASE = "phase"  # data: from, to
    SEARCH = "search"  # data: search, origin_m, best_m, best_cost, reinitialisations, ...
    SEARCH_INFEASIBLE = "search_infeasible"
    SEARCH_LIMIT = "search_limit"
    WAYPOINT = "waypoint"
    NODE_OCCUPIED = "node_occupied"
    WATCHDOG = "watchdog"
    UAV_LOST = "uav_lost"
    NODE_LEFT = "node_left"  # a relay found away from its node flies back to it
    MISSION_COMPLETE = "mission_complete"
    MISSION_FAILED = "mission_failed"


@dataclass(frozen=True, slots=True)
class Observation:
    """What is known of one vehicle at the step's time.

    ``available=False``: lost for good (``position_m`` its last known position, kept
    clear while it may still fly there; ``flying=False``: it cannot, e.g. it disarmed).
    ``contact=False``: out of contact for now (cut off beyond a broken chain): the UAV
    keeps its state and its clocks stand still, no decision is taken for it until it is
    heard again.
    """

    uav_id: int
    position_m: FloatArray
    velocity_mps: FloatArray
    available: bool = True
    contact: bool = True
    flying: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", frozen_point(self.position_m, "position_m"))
        object.__setattr__(self, "velocity_mps", frozen_point(self.velocity_mps, "velocity_mps"))


@dataclass(frozen=True, slots=True)
class Command:
    """What one vehicle should do until the next step.

    ``velocity_mps`` is the behaviour controller's V, already clamped to the speed limit
    (and filtered for clearance with the "safe" controller); ``goal_m`` the point it is
    steering to (the pursuit point on a route, a PSO point, a node); ``hold`` means the
    vehicle should keep station at ``goal_m``.
    """

    uav_id: int
    velocity_mps: FloatArray
    goal_m: FloatArray
    hold: bool


@dataclass(frozen=True, slots=True)
class Event:
    """A record of something that happened: state transitions, searches, faults."""

    time_s: float
    kind: EventKind
    uav_id: int | None
    data: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    @classmethod
    def make(cls, time_s: float, kind: EventKind, uav_id: int | None, **data: Any) -> Event:
        return cls(time_s, kind, uav_id, MappingProxyType(data))


@dataclass(frozen=True, slots=True, eq=False)
class DeploymentConfig:
    """Everything the step function needs that never changes during a mission."""

    base_m: FloatArray
    target_m: FloatArray
    obstacles: Obstacles
    terrain: Terrain
    uav: UavParams
    pso: PsoParams
    behavior: BehaviorParams
    deployment: DeploymentParams
    seed: int
    uav_ids: tuple[int, ...]
    search: SearchFn
    clearance: ClearanceFilter
    walls_m: FloatArray  # R_k + D: inside is a collision
    plan_radii_m: FloatArray  # R_k + D + the planning gap: what planned paths keep
    radio: RadioParams = field(default_factory=RadioParams)  # line-of-sight sampling

    @property
    def safe(self) -> bool:
        return self.behavior.controller == "safe"


@dataclass(frozen=True, slots=True, eq=False)
class Watchdog:
    """No-progress detector of one leg: best distance still to go and since when."""

    best_m: float = float("inf")
    since_s: float = 0.0
    trips: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class UavState:
    uav_id: int
    phase: Phase
    position_m: FloatArray
    heading_rad: float = 0.0
    task: Task = Task.EXTEND
    chain_index: int = 0  # the node it builds or replaces (1 = first after the base)
    leg: Leg = Leg.HOLD
    goal_m: FloatArray | None = None  # end of the current leg (or the station it holds)
    route: Route | None = None  # what it follows towards goal_m (pursuit)
    route_s: float = 0.0  # progress along the route, metres
    vias: tuple[FloatArray, ...] = ()  # paper controller: nodes to pass, in order
    via_index: int = 0
    arrive_tol_m: float = 0.0  # the explore leg's goal counts as reached within this
    search_origin_m: FloatArray | None = None  # the last point reached while exploring
    searches: int = 0
    temporary_goals: tuple[FloatArray, ...] = ()
    dispatched_s: float | None = None
    explore_s: float | None = None
    occupied_s: float | None = None
    node_m: FloatArray | None = None
    reached_destination: bool = False
    watchdog: Watchdog = Watchdog()
    watchdog_trips: int = 0  # over the whole flight
    abandoned: int = 0  # explore points given up after repeated watchdog trips
    contact: bool = True  # heard by the ground station (False: cut off beyond a break)
    returning: bool = False  # a relay flying back to its own node (Assigned, task replace)
    hazard: bool = False  # lost, and its last known position is kept clear

    @property
    def flying(self) -> bool:
        return self.phase in (Phase.ASSIGNED, Phase.EXPLORE)


@dataclass(frozen=True, slots=True, eq=False)
class DeploymentState:
    config: DeploymentConfig
    time_s: float
    uavs: tuple[UavState, ...]
    nodes_m: tuple[FloatArray, ...] = ()  # node 1..k of the chain (the base is node 0)
    node_owner: tuple[int | None, ...] = ()  # uav id holding each node (None: lost)
    legs: tuple[FloatArray, ...] = ()  # clear path from node j-1 to node j, per node
    status: Status = Status.RUNNING
    reason: str = ""
    complete_s: float | None = None

    def uav(self, uav_id: int) -> UavState:
        for u in self.uavs:
            if u.uav_id == uav_id:
                return u
        raise KeyError(f"no UAV {uav_id} in this deployment")

    def node(self, index: int) -> FloatArray:
        """Node ``index`` of the chain; 0 is the base station."""
        return self.config.base_m if index == 0 else self.nodes_m[index - 1]

    @property
    def chain_complete(self) -> bool:
        """The chain reaches the destination and every node is held by a UAV in contact."""
        by_id = {u.uav_id: u for u in self.uavs}
        return bool(
            self.nodes_m
            and same_point(self.nodes_m[-1], self.config.target_m)
            and all(
                owner is not None and by_id[owner].phase is Phase.OCCUPIED and by_id[owner].contact
                for owner in self.node_owner
            )
        )


# A PSO search's result: (the best point or None, the event kind, the event's data).
SearchAnswer = tuple[FloatArray | None, EventKind, dict[str, object]]


@dataclass(frozen=True, slots=True, eq=False)
class SearchRequest:
    """A PSO search the step needs before it can go on (the step's one slow part).

    The driver runs it (``planner.run_search`` with these arguments: synchronously
    offline, in a worker thread live) and steps again with its answer under ``key``;
    the search draws from ``default_rng([seed, uav_id, k])``, so where it runs changes
    nothing of its result.
    """

    uav_id: int
    k: int  # the UAV's k-th search
    origin_m: FloatArray
    previous_m: FloatArray

    @property
    def key(self) -> tuple[int, int]:
        return (self.uav_id, self.k)
