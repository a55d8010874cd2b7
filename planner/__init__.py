"""SkyRelay's pure planner: terrain, obstacles, fitness F1-F4, PSO, behaviours, deployment.

Nothing in this package opens a socket, reads a clock or writes a file, except the
terrain loader and mission reader (reading) and the report/plot writers (writing).
"""

from planner.errors import InfeasiblePlanError, MissionError, PlannerError, TerrainError
from planner.geo import GeoOrigin, geodetic_to_mission, mission_to_geodetic
from planner.mission import Mission, MissionFile, load_mission, parse_mission_text
from planner.obstacles import Obstacles
from planner.params import (
    BehaviorParams,
    DeploymentParams,
    PsoParams,
    SimulationParams,
    UavParams,
)
from planner.terrain import Terrain
from planner.terrain_io import load_terrain

__all__ = [
    "BehaviorParams",
    "DeploymentParams",
    "GeoOrigin",
    "InfeasiblePlanError",
    "Mission",
    "MissionError",
    "MissionFile",
    "Obstacles",
    "PlannerError",
    "PsoParams",
    "SimulationParams",
    "Terrain",
    "TerrainError",
    "UavParams",
    "geodetic_to_mission",
    "load_mission",
    "load_terrain",
    "mission_to_geodetic",
    "parse_mission_text",
]
