"""SkyRelay's pure planner: terrain, obstacles, fitness F1-F4, PSO, behaviours, deployment.

Nothing in this package opens a socket, reads a clock or writes a file, except the
terrain loader and mission reader (reading) and the report/plot writers (writing).
The plots (matplotlib) are left out of these re-exports: import ``planner.plots``.

``fitness`` itself is imported from ``planner.fitness`` (in the package, the name is its
module's). The names load their module on first use (PEP 562), so that a process that
needs a mission and a terrain (the fleet, the emulator) does not pay for scipy's graph search or
the PSO at start-up.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyrelay.lazy import lazy_getattr

if TYPE_CHECKING:
    from planner.behaviours import paper_velocity
    from planner.clearpath import plan_clear_path, segment_distances
    from planner.deployment import (
        WATCHDOG_WINDOW_S,
        answer_search,
        initial_state,
        step,
        step_or_search,
    )
    from planner.deployment_config import config_from_mission, run_search
    from planner.deployment_types import (
        Command,
        DeploymentConfig,
        DeploymentState,
        Event,
        EventKind,
        Leg,
        Observation,
        Phase,
        SearchAnswer,
        SearchFn,
        SearchRequest,
        Status,
    )
    from planner.errors import InfeasiblePlanError, MissionError, PlannerError, TerrainError
    from planner.fitness import SearchProblem, fitness_terms
    from planner.geo import (
        GeoOrigin,
        LocalFrame,
        enu_to_ned,
        geodetic_to_mission,
        mission_to_geodetic,
        ned_to_enu,
        origin_placing,
        pulled_within,
    )
    from planner.link_model import LinkModel, Links, delivered, loss_probability
    from planner.mission import (
        Mission,
        MissionFile,
        build_mission,
        load_mission,
        parse_mission_text,
        validate_mission_data,
    )
    from planner.obstacles import Obstacles
    from planner.offline import SimulationResult, simulate
    from planner.params import (
        BehaviorParams,
        DeploymentParams,
        PsoParams,
        RadioParams,
        SimulationParams,
        TerrainSpec,
        UavParams,
    )
    from planner.pso import PsoResult
    from planner.pso import search as pso_search
    from planner.report import build_report, json_ready, write_report
    from planner.routing import Route, Topology, Unreachable, best_routes, topology
    from planner.safety import ClearanceFilter
    from planner.sight import line_of_sight
    from planner.terrain import Terrain
    from planner.terrain_io import BUILTIN_PREFIX, load_terrain, resolve_dem_path

# name -> (module, attribute)
_LAZY: dict[str, tuple[str, str]] = {
    "paper_velocity": ("planner.behaviours", "paper_velocity"),
    "plan_clear_path": ("planner.clearpath", "plan_clear_path"),
    "segment_distances": ("planner.clearpath", "segment_distances"),
    "WATCHDOG_WINDOW_S": ("planner.deployment", "WATCHDOG_WINDOW_S"),
    "initial_state": ("planner.deployment", "initial_state"),
    "step": ("planner.deployment", "step"),
    "config_from_mission": ("planner.deployment_config", "config_from_mission"),
    "run_search": ("planner.deployment_config", "run_search"),
    "Command": ("planner.deployment_types", "Command"),
    "DeploymentConfig": ("planner.deployment_types", "DeploymentConfig"),
    "DeploymentState": ("planner.deployment_types", "DeploymentState"),
    "Event": ("planner.deployment_types", "Event"),
    "EventKind": ("planner.deployment_types", "EventKind"),
    "Leg": ("planner.deployment_types", "Leg"),
    "Observation": ("planner.deployment_types", "Observation"),
    "Phase": ("planner.deployment_types", "Phase"),
    "SearchFn": ("planner.deployment_types", "SearchFn"),
    "SearchRequest": ("planner.deployment_types", "SearchRequest"),
    "SearchAnswer": ("planner.deployment_types", "SearchAnswer"),
    "step_or_search": ("planner.deployment", "step_or_search"),
    "answer_search": ("planner.deployment", "answer_search"),
    "Status": ("planner.deployment_types", "Status"),
    "InfeasiblePlanError": ("planner.errors", "InfeasiblePlanError"),
    "MissionError": ("planner.errors", "MissionError"),
    "PlannerError": ("planner.errors", "PlannerError"),
    "TerrainError": ("planner.errors", "TerrainError"),
    "SearchProblem": ("planner.fitness", "SearchProblem"),
    "fitness_terms": ("planner.fitness", "fitness_terms"),
    "GeoOrigin": ("planner.geo", "GeoOrigin"),
    "LocalFrame": ("planner.geo", "LocalFrame"),
    "geodetic_to_mission": ("planner.geo", "geodetic_to_mission"),
    "mission_to_geodetic": ("planner.geo", "mission_to_geodetic"),
    "origin_placing": ("planner.geo", "origin_placing"),
    "pulled_within": ("planner.geo", "pulled_within"),
    "enu_to_ned": ("planner.geo", "enu_to_ned"),
    "ned_to_enu": ("planner.geo", "ned_to_enu"),
    "LinkModel": ("planner.link_model", "LinkModel"),
    "Links": ("planner.link_model", "Links"),
    "delivered": ("planner.link_model", "delivered"),
    "loss_probability": ("planner.link_model", "loss_probability"),
    "Mission": ("planner.mission", "Mission"),
    "MissionFile": ("planner.mission", "MissionFile"),
    "load_mission": ("planner.mission", "load_mission"),
    "parse_mission_text": ("planner.mission", "parse_mission_text"),
    "build_mission": ("planner.mission", "build_mission"),
    "validate_mission_data": ("planner.mission", "validate_mission_data"),
    "Obstacles": ("planner.obstacles", "Obstacles"),
    "SimulationResult": ("planner.offline", "SimulationResult"),
    "simulate": ("planner.offline", "simulate"),
    "BehaviorParams": ("planner.params", "BehaviorParams"),
    "DeploymentParams": ("planner.params", "DeploymentParams"),
    "PsoParams": ("planner.params", "PsoParams"),
    "RadioParams": ("planner.params", "RadioParams"),
    "SimulationParams": ("planner.params", "SimulationParams"),
    "UavParams": ("planner.params", "UavParams"),
    "TerrainSpec": ("planner.params", "TerrainSpec"),
    "PsoResult": ("planner.pso", "PsoResult"),
    "pso_search": ("planner.pso", "search"),
    "build_report": ("planner.report", "build_report"),
    "write_report": ("planner.report", "write_report"),
    "json_ready": ("planner.report", "json_ready"),
    "Route": ("planner.routing", "Route"),
    "Topology": ("planner.routing", "Topology"),
    "Unreachable": ("planner.routing", "Unreachable"),
    "best_routes": ("planner.routing", "best_routes"),
    "topology": ("planner.routing", "topology"),
    "ClearanceFilter": ("planner.safety", "ClearanceFilter"),
    "line_of_sight": ("planner.sight", "line_of_sight"),
    "Terrain": ("planner.terrain", "Terrain"),
    "load_terrain": ("planner.terrain_io", "load_terrain"),
    "resolve_dem_path": ("planner.terrain_io", "resolve_dem_path"),
    "BUILTIN_PREFIX": ("planner.terrain_io", "BUILTIN_PREFIX"),
}

__all__ = [
    "BUILTIN_PREFIX",
    "WATCHDOG_WINDOW_S",
    "BehaviorParams",
    "ClearanceFilter",
    "Command",
    "DeploymentConfig",
    "DeploymentParams",
    "DeploymentState",
    "Event",
    "EventKind",
    "GeoOrigin",
    "InfeasiblePlanError",
    "Leg",
    "LinkModel",
    "Links",
    "LocalFrame",
    "Mission",
    "MissionError",
    "MissionFile",
    "Observation",
    "Obstacles",
    "Phase",
    "PlannerError",
    "PsoParams",
    "PsoResult",
    "RadioParams",
    "Route",
    "SearchAnswer",
    "SearchFn",
    "SearchProblem",
    "SearchRequest",
    "SimulationParams",
    "SimulationResult",
    "Status",
    "Terrain",
    "TerrainError",
    "TerrainSpec",
    "Topology",
    "UavParams",
    "Unreachable",
    "answer_search",
    "best_routes",
    "build_mission",
    "build_report",
    "config_from_mission",
    "delivered",
    "enu_to_ned",
    "fitness_terms",
    "geodetic_to_mission",
    "initial_state",
    "json_ready",
    "line_of_sight",
    "load_mission",
    "load_terrain",
    "loss_probability",
    "mission_to_geodetic",
    "ned_to_enu",
    "origin_placing",
    "paper_velocity",
    "parse_mission_text",
    "plan_clear_path",
    "pso_search",
    "pulled_within",
    "resolve_dem_path",
    "run_search",
    "segment_distances",
    "simulate",
    "step",
    "step_or_search",
    "topology",
    "validate_mission_data",
    "write_report",
]


__getattr__ = lazy_getattr(__name__, _LAZY, globals())
