"""The executor's values: parameters, operator controls, the outcome, the listener's view."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Protocol

from ground_station.executor.fleet import FleetVehicle
from planner import DeploymentState, SimulationResult


class Control(StrEnum):
    ABORT = "abort"
    PAUSE = "pause"
    RESUME = "resume"
    RTL = "rtl"
    INTERRUPT = "interrupt"  # SIGINT: home, then exit


class ExecutorError(Exception):
    """A runtime fault before or outside the mission logic (no vehicle could take off, ...)."""


_MAY_BE_ZERO = frozenset({"linger_s"})


@dataclass(frozen=True, slots=True, kw_only=True)
class ExecutorParams:
    """Timings in simulated seconds (mission time); distances in metres."""

    control_period_s: float = 0.08
    # the links re-send the latest setpoint this long after the last one: only when a step
    # is late (the 10 Hz floor), never on top of steps that come on time
    resend_period_s: float = 0.1
    heartbeat_timeout_s: float = 5.0
    mode_grace_s: float = 10.0
    settle_s: float = 30.0  # at most, after the chain is complete (see _settled)
    settle_tolerance_m: float = 0.5
    ready_timeout_s: float = 60.0  # position and home known
    takeoff_timeout_s: float = 300.0
    landing_timeout_s: float = 900.0  # after SIGINT's RTL
    carrot_lead_s: float = 0.1
    # flying UAVs stay this far inside their predecessor's radio reach (steering.py)
    keep_margin_m: float = 2.0
    # after the chain is complete: keep it on station this long, repairing it meanwhile
    linger_s: float = 0.0
    cut_off_timeout_s: float = 120.0  # a vehicle cut off beyond a break, not heard again
    regain_grace_s: float = 60.0  # a regained vehicle back in its setpoint mode (chain_watch)

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name in _MAY_BE_ZERO and math.isfinite(value) and value == 0:
                continue
            if not (math.isfinite(value) and value > 0):
                unit = "metres" if name.endswith("_m") else "seconds"
                raise ValueError(f"{name} must be a positive number of {unit}, got {value}")
        if self.control_period_s > 0.1:
            raise ValueError(
                f"control_period_s must be at most 0.1 s (10 Hz), got {self.control_period_s}"
            )


@dataclass(frozen=True, slots=True)
class StepView:
    """What a progress display or the MQTT glue sees after each step."""

    time_s: float
    state: DeploymentState
    vehicles: tuple[FleetVehicle, ...]
    paused: bool


@dataclass(frozen=True, slots=True)
class Outcome:
    """How the mission ended: ``status`` complete / failed / aborted / rtl / interrupted."""

    status: str
    reason: str
    exit_code: int
    result: SimulationResult | None = None


class ExecutorListener(Protocol):
    def on_event(self, payload: dict[str, Any]) -> None: ...

    def on_step(self, view: StepView) -> None: ...


class NoListener:
    def on_event(self, payload: dict[str, Any]) -> None:
        pass

    def on_step(self, view: StepView) -> None:
        pass
