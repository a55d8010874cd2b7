"""Simulated multirotors that speak MAVLink over UDP (PX4 and ArduPilot flavours).

Layers (STYLE.md seam 4): :mod:`~vehicle_sim.dynamics` is a pure step function,
:mod:`~vehicle_sim.autopilot` the synchronous flight-controller logic, and the MAVLink
face turns bytes into intents and state into bytes; only the server touches sockets
and clocks.
"""

from planner import LocalFrame
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.dynamics import Demand, DynamicsParams, VehicleState, step
from vehicle_sim.errors import SimConfigError, SimError
from vehicle_sim.failsafe import Action, FailsafeInputs, FailsafeMemory, evaluate
from vehicle_sim.flavours import ARDUPILOT, FLAVOURS, PX4, Flavour, Mode
from vehicle_sim.fleet import FleetConfig
from vehicle_sim.gps import GpsError, GpsNoiseParams
from vehicle_sim.intents import Command, Faults, MissionItem, Setpoint
from vehicle_sim.mavlink_face import MavlinkFace
from vehicle_sim.params import ParamDef, ParamStore, ParamType
from vehicle_sim.server import Fleet, serve
from vehicle_sim.world import DemGround, FlatGround, Ground

__all__ = [
    "ARDUPILOT",
    "FLAVOURS",
    "PX4",
    "Action",
    "Autopilot",
    "Command",
    "DemGround",
    "Demand",
    "DynamicsParams",
    "FailsafeInputs",
    "FailsafeMemory",
    "Faults",
    "FlatGround",
    "Flavour",
    "Fleet",
    "FleetConfig",
    "GpsError",
    "GpsNoiseParams",
    "Ground",
    "LocalFrame",
    "MavlinkFace",
    "MissionItem",
    "Mode",
    "ParamDef",
    "ParamStore",
    "ParamType",
    "Setpoint",
    "SimConfigError",
    "SimError",
    "VehicleState",
    "evaluate",
    "serve",
    "step",
]
