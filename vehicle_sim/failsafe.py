"""Failsafe decisions: a pure function of the vehicle's situation, its parameters and time.

``evaluate(inputs, params, memory)`` returns the action to take now plus the memory to
pass next time, so the whole logic runs on a virtual clock in tests and behaves the same
at any ``--speedup``. Parameters are the real ones:

Which conditions exist and what each does is the firmware's
(``Flavour.failsafe_conditions``: vehicle_sim/firmware/); what happens once one begins
(act once, remember it while it lasts, a hold delay first where the firmware has one)
is here.

Each condition acts once when it starts and is remembered while it lasts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Protocol

from vehicle_sim.flavour import Mode

if TYPE_CHECKING:
    from vehicle_sim.flavour import Flavour

SEV_CRITICAL = 2
SEV_WARNING = 4
SEV_INFO = 6


class Action(IntEnum):
    """Failsafe reactions, ordered by severity (a bigger one wins)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    BRAKE = 3
    RTL = 4
    LAND = 5
    DISARM = 6
    TERMINATE = 7


@dataclass(frozen=True, slots=True)
class FailsafeInputs:
    now_s: float
    armed: bool
    landed: bool
    mode: Mode
    chosen_mode: Mode | None = None  # the last a user selected (PX4's user_intended_mode)
    last_setpoint_s: float = math.nan  # NaN: never
    last_gcs_s: float = math.nan  # NaN: no (qualifying) GCS seen yet
    has_stick: bool = False  # a pilot's stick input (MANUAL_CONTROL) is current
    battery_fraction: float = 1.0
    battery_remaining_mah: float = math.inf
    battery_voltage_v: float = math.inf
    distance_from_home_m: float = 0.0
    height_above_home_m: float = 0.0


@dataclass(frozen=True, slots=True)
class FailsafeMemory:
    active: frozenset[str] = frozenset()
    pending: Action = Action.NONE
    pending_reason: str = ""
    pending_due_s: float = math.inf

    def without_pending(self) -> FailsafeMemory:
        return FailsafeMemory(self.active)


@dataclass(frozen=True, slots=True)
class Decision:
    action: Action
    reason: str
    memory: FailsafeMemory
    messages: tuple[tuple[int, str], ...] = field(default=())


class ParamsView(Protocol):
    def __getitem__(self, name: str, /) -> float: ...
    def get(self, name: str, default: float = ..., /) -> float: ...


def evaluate(
    inputs: FailsafeInputs, params: ParamsView, memory: FailsafeMemory, *, flavour: Flavour
) -> Decision:
    """The failsafe action due now (``Action.NONE`` most of the time)."""
    conditions = flavour.failsafe_conditions(inputs, params)
    active = frozenset(conditions)
    messages: list[tuple[int, str]] = []
    best, reason = Action.NONE, ""
    pending, pending_reason, pending_due = (
        memory.pending,
        memory.pending_reason,
        memory.pending_due_s,
    )
    delay = flavour.failsafe_delay_param
    delay_s = params.get(delay, 0.0) if delay is not None else 0.0
    for name, (action, text) in conditions.items():
        if name in memory.active:
            continue
        messages.append((SEV_CRITICAL if action > Action.WARN else SEV_WARNING, text))
        now_action, later = _react(
            name, action, inputs, landed_disarms=flavour.landed_failsafe_disarms, delay_s=delay_s
        )
        if later > pending:
            pending, pending_reason, pending_due = later, text, inputs.now_s + delay_s
        if now_action > best:
            best, reason = now_action, text
    for name in memory.active - active:
        if name == "gcs":
            messages.append((SEV_CRITICAL, "GCS Failsafe Cleared"))
        elif name == "datalink":
            messages.append((SEV_INFO, "Data link regained"))
    if pending is not Action.NONE and inputs.now_s >= pending_due:
        if pending > best:
            best, reason = pending, pending_reason
        pending, pending_reason, pending_due = Action.NONE, "", math.inf
    if pending is not Action.NONE and not active:
        pending, pending_reason, pending_due = Action.NONE, "", math.inf  # cause went away
    mem = FailsafeMemory(active, pending, pending_reason, pending_due)
    return Decision(best, reason, mem, tuple(messages))


def _react(
    name: str, action: Action, i: FailsafeInputs, *, landed_disarms: bool, delay_s: float
) -> tuple[Action, Action]:
    """(what to do now, what to do after the hold delay) for a condition that just began."""
    leave_offboard = Action.HOLD if name == "offboard" else Action.NONE
    if action is Action.WARN:
        return (leave_offboard or Action.WARN), Action.NONE
    if not i.armed:
        return leave_offboard, Action.NONE
    if i.landed:
        return (Action.DISARM if landed_disarms else leave_offboard), Action.NONE
    if delay_s > 0 and action in (Action.RTL, Action.LAND):
        # PX4 holds for COM_FAIL_ACT_T first, so that an operator can take over
        return Action.HOLD, action
    return action, Action.NONE
