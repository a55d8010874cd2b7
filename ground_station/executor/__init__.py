"""The live mission executor: the planner's deployment flown over MAVLink links.

``GcsApp`` (app.py) is the whole ground station of ``skyrelay gcs``; ``MissionExecutor``
(executor.py) its heart, usable on its own with any VehicleLink implementation.
"""

from ground_station.executor.app import GcsApp, GcsConfig, GcsRuntimeError, RunSummary, TlogSink
from ground_station.executor.executor import MissionExecutor
from ground_station.executor.fleet import (
    Discovered,
    FleetError,
    FleetVehicle,
    assign_uav_ids,
    discover,
)
from ground_station.executor.live_result import LiveRecorder
from ground_station.executor.observe import ObserveParams, observe
from ground_station.executor.prepare import origin_for
from ground_station.executor.setpoints import GlobalSetpoint, Target, carrot, to_global
from ground_station.executor.types import (
    Control,
    ExecutorError,
    ExecutorListener,
    ExecutorParams,
    Outcome,
    StepView,
)
from skyrelay.clock import Clock, ScaledClock

__all__ = [
    "Clock",
    "Control",
    "Discovered",
    "ExecutorError",
    "ExecutorListener",
    "ExecutorParams",
    "FleetError",
    "FleetVehicle",
    "GcsApp",
    "GcsConfig",
    "GcsRuntimeError",
    "GlobalSetpoint",
    "LiveRecorder",
    "MissionExecutor",
    "ObserveParams",
    "Outcome",
    "RunSummary",
    "ScaledClock",
    "StepView",
    "Target",
    "TlogSink",
    "assign_uav_ids",
    "carrot",
    "discover",
    "observe",
    "origin_for",
    "to_global",
]
