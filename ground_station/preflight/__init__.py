"""The pre-flight gate: checks each vehicle's link, telemetry and configuration before a
mission, and (with ``--fix``) sets what it may. ``checks`` holds the pure rules, ``gate``
runs them over live links."""

from __future__ import annotations

from typing import TYPE_CHECKING

from skyrelay.lazy import lazy_getattr

if TYPE_CHECKING:
    from ground_station.preflight.checks import MissionFence, PreflightParams, mission_fence
    from ground_station.preflight.gate import PreflightGate

# Loaded on first use (PEP 562), as ground_station.executor's names are: the gate and the
# executor's app import each other's packages.
_NAMES = {
    "MissionFence": "ground_station.preflight.checks",
    "PreflightParams": "ground_station.preflight.checks",
    "mission_fence": "ground_station.preflight.checks",
    "PreflightGate": "ground_station.preflight.gate",
}
__getattr__ = lazy_getattr(__name__, _NAMES, globals())

__all__ = ["MissionFence", "PreflightGate", "PreflightParams", "mission_fence"]
