"""The pre-flight gate: checks each vehicle's link, telemetry and configuration before a
mission, and (with ``--fix``) sets what it may. ``checks`` holds the pure rules, ``gate``
runs them over live links."""

from ground_station.preflight.checks import MissionFence, PreflightParams, mission_fence
from ground_station.preflight.gate import PreflightGate

__all__ = ["MissionFence", "PreflightGate", "PreflightParams", "mission_fence"]
