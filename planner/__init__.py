"""SkyRelay's pure planner: terrain, obstacles, fitness F1-F4, PSO, behaviours, deployment.

Nothing in this package opens a socket, reads a clock or writes a file, except the
terrain loader and mission reader (reading) and the report/plot writers (writing).
The plots (matplotlib) are left out of these re-exports: import ``planner.plots``.
"""

from planner.behaviours import paper_velocity
from planner.clearpath import plan_clear_path, segment_distances
from planner.deployment import WATCHDOG_WINDOW_S, initial_state, step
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
    SearchFn,
    Status,
)
from planner.errors import InfeasiblePlanError, MissionError, PlannerError, TerrainError
from planner.fitness import SearchProblem, fitness, fitness_terms
from planner.geo import GeoOrigin, LocalFrame, geodetic_to_mission, mission_to_geodetic
from planner.link_model import LinkModel, Links, delivered, loss_probability
from planner.mission import Mission, MissionFile, load_mission, parse_mission_text
from planner.obstacles import Obstacles
from planner.offline import SimulationResult, simulate
from planner.params import (
    BehaviorParams,
    DeploymentParams,
    PsoParams,
    RadioParams,
    SimulationParams,
    UavParams,
)
from planner.pso import PsoResult
from planner.pso import search as pso_search
from planner.report import build_report, write_report
from planner.routing import Route, Topology, Unreachable, best_routes, topology
from planner.safety import ClearanceFilter
from planner.sight import line_of_sight
from planner.terrain import Terrain
from planner.terrain_io import load_terrain

__all__ = [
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
    "SearchFn",
    "SearchProblem",
    "SimulationParams",
    "SimulationResult",
    "Status",
    "Terrain",
    "TerrainError",
    "Topology",
    "UavParams",
    "Unreachable",
    "best_routes",
    "build_report",
    "config_from_mission",
    "delivered",
    "fitness",
    "fitness_terms",
    "geodetic_to_mission",
    "initial_state",
    "line_of_sight",
    "load_mission",
    "load_terrain",
    "loss_probability",
    "mission_to_geodetic",
    "paper_velocity",
    "parse_mission_text",
    "plan_clear_path",
    "pso_search",
    "run_search",
    "segment_distances",
    "simulate",
    "step",
    "topology",
    "write_report",
]
