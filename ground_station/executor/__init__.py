"""The live mission executor: the planner's deployment flown over MAVLink links.

``GcsApp`` (app.py) is the whole ground station of ``skyrelay gcs``; ``MissionExecutor``
(executor.py) its heart, usable on its own with any VehicleLink implementation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyrelay.lazy import lazy_getattr

if TYPE_CHECKING:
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
    from ground_station.executor.observe import ObserveParams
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

# Loaded on first use (PEP 562): the pre-flight gate imports the fleet module, and the
# app imports the gate; an eager __init__ would knot the two packages at import time.
_NAMES = {
    "Clock": "skyrelay.clock",
    "Control": "ground_station.executor.types",
    "Discovered": "ground_station.executor.fleet",
    "ExecutorError": "ground_station.executor.types",
    "ExecutorListener": "ground_station.executor.types",
    "ExecutorParams": "ground_station.executor.types",
    "FleetError": "ground_station.executor.fleet",
    "FleetVehicle": "ground_station.executor.fleet",
    "GcsApp": "ground_station.executor.app",
    "GcsConfig": "ground_station.executor.app",
    "GcsRuntimeError": "ground_station.executor.app",
    "GlobalSetpoint": "ground_station.executor.setpoints",
    "LiveRecorder": "ground_station.executor.live_result",
    "MissionExecutor": "ground_station.executor.executor",
    "ObserveParams": "ground_station.executor.observe",
    "Outcome": "ground_station.executor.types",
    "RunSummary": "ground_station.executor.app",
    "ScaledClock": "skyrelay.clock",
    "StepView": "ground_station.executor.types",
    "Target": "ground_station.executor.setpoints",
    "TlogSink": "ground_station.executor.app",
    "assign_uav_ids": "ground_station.executor.fleet",
    "carrot": "ground_station.executor.setpoints",
    "discover": "ground_station.executor.fleet",
    "origin_for": "ground_station.executor.prepare",
    "to_global": "ground_station.executor.setpoints",
}
__getattr__ = lazy_getattr(__name__, _NAMES, globals())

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
    "origin_for",
    "to_global",
]
