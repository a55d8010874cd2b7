"""Failsafe decisions: a pure function of the vehicle's situation, its parameters and time.

``evaluate(inputs, params, memory)`` returns the action to take now plus the memory to
pass next time, so the whole logic runs on a virtual clock in tests and behaves the same
at any ``--speedup``. Parameters are the real ones:

PX4 (failsafe framework, v1.14): offboard loss after ``COM_OF_LOSS_T`` leaves OFFBOARD at
once (Hold), then after the ``COM_FAIL_ACT_T`` hold delay does ``COM_OBL_RC_ACT``;
data-link loss after ``COM_DL_LOSS_T`` seconds without a MAV_TYPE_GCS heartbeat (only once
a GCS was seen) does ``NAV_DLL_ACT`` after the same hold delay; battery below
``BAT_LOW_THR`` warns, below ``BAT_CRIT_THR`` / ``BAT_EMERGEN_THR`` does
``COM_LOW_BAT_ACT``; geofence (``GF_MAX_HOR_DIST`` / ``GF_MAX_VER_DIST`` from home, 0 =
off) does ``GF_ACTION``.

ArduCopter: GCS failsafe after ``FS_GCS_TIMEOUT`` without a heartbeat from
``SYSID_MYGCS`` (inactive until that GCS was seen) does ``FS_GCS_ENABLE``, disarming if
landed; battery below ``BATT_LOW_MAH`` / ``BATT_LOW_VOLT`` does ``BATT_FS_LOW_ACT``,
below the critical pair ``BATT_FS_CRT_ACT``; fence (``FENCE_ENABLE``, ``FENCE_TYPE``
bits 0 altitude / 1 circle, ``FENCE_ALT_MAX``, ``FENCE_RADIUS``) does ``FENCE_ACTION``.
SmartRTL is not simulated: "SmartRTL or X" actions take X's fallback as the firmware
does when it has no SmartRTL path.

Each condition acts once when it starts and is remembered while it lasts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from math import isnan
from typing import Protocol

from vehicle_sim.flavours import Mode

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
    last_setpoint_s: float = math.nan  # NaN: never
    last_gcs_s: float = math.nan  # NaN: no (qualifying) GCS seen yet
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


_PX4_OBL = {
    0: Action.HOLD,
    1: Action.HOLD,
    2: Action.HOLD,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.HOLD,
    6: Action.TERMINATE,
    7: Action.DISARM,
}  # 0-2 need RC: Hold
_PX4_DLL = {1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.DISARM}
_PX4_GF = {1: Action.WARN, 2: Action.HOLD, 3: Action.RTL, 4: Action.TERMINATE, 5: Action.LAND}
_AP_GCS = {
    1: Action.RTL,
    2: Action.RTL,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.LAND,
    6: Action.RTL,
    7: Action.BRAKE,
}
_AP_BATT = {
    0: Action.WARN,
    1: Action.LAND,
    2: Action.RTL,
    3: Action.RTL,
    4: Action.LAND,
    5: Action.TERMINATE,
    6: Action.RTL,
}
_AP_FENCE = {
    0: Action.WARN,
    1: Action.RTL,
    2: Action.LAND,
    3: Action.RTL,
    4: Action.BRAKE,
    5: Action.LAND,
}


def evaluate(
    inputs: FailsafeInputs, params: ParamsView, memory: FailsafeMemory, *, px4: bool
) -> Decision:
    """The failsafe action due now (``Action.NONE`` most of the time)."""
    conditions = _px4_conditions(inputs, params) if px4 else _ardupilot_conditions(inputs, params)
    active = frozenset(conditions)
    messages: list[tuple[int, str]] = []
    best, reason = Action.NONE, ""
    pending, pending_reason, pending_due = (
        memory.pending,
        memory.pending_reason,
        memory.pending_due_s,
    )
    delay_s = params.get("COM_FAIL_ACT_T", 0.0) if px4 else 0.0
    for name, (action, text) in conditions.items():
        if name in memory.active:
            continue
        messages.append((SEV_CRITICAL if action > Action.WARN else SEV_WARNING, text))
        now_action, later = _react(name, action, inputs, px4=px4, delay_s=delay_s)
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
    name: str, action: Action, i: FailsafeInputs, *, px4: bool, delay_s: float
) -> tuple[Action, Action]:
    """(what to do now, what to do after the hold delay) for a condition that just began."""
    leave_offboard = Action.HOLD if name == "offboard" else Action.NONE
    if action is Action.WARN:
        return (leave_offboard or Action.WARN), Action.NONE
    if not i.armed:
        return leave_offboard, Action.NONE
    if i.landed:
        return (leave_offboard if px4 else Action.DISARM), Action.NONE
    if px4 and delay_s > 0 and action in (Action.RTL, Action.LAND):
        # PX4 holds for COM_FAIL_ACT_T first, so that an operator can take over
        return Action.HOLD, action
    return action, Action.NONE


def _px4_conditions(i: FailsafeInputs, p: ParamsView) -> dict[str, tuple[Action, str]]:
    out: dict[str, tuple[Action, str]] = {}
    if i.mode is Mode.OFFBOARD and not (i.now_s - i.last_setpoint_s <= p["COM_OF_LOSS_T"]):
        action = _PX4_OBL.get(int(p["COM_OBL_RC_ACT"]), Action.HOLD)
        out["offboard"] = (action, "Failsafe activated: no offboard signal")
    if (
        i.armed
        and p["NAV_DLL_ACT"] != 0
        and not isnan(i.last_gcs_s)
        and i.now_s - i.last_gcs_s > p["COM_DL_LOSS_T"]
    ):
        out["datalink"] = (
            _PX4_DLL.get(int(p["NAV_DLL_ACT"]), Action.HOLD),
            "Failsafe activated: no connection to ground station",
        )
    bat_act = int(p["COM_LOW_BAT_ACT"])
    if i.battery_fraction < p["BAT_EMERGEN_THR"]:
        action = Action.LAND if bat_act in (2, 3) else Action.WARN
        out["battery_emergency"] = (action, "Emergency battery level! Landing")
    elif i.battery_fraction < p["BAT_CRIT_THR"]:
        action = {2: Action.LAND, 3: Action.RTL}.get(bat_act, Action.WARN)
        out["battery_critical"] = (action, "Critical battery level! Return")
    elif i.battery_fraction < p["BAT_LOW_THR"]:
        out["battery_low"] = (Action.WARN, "Low battery level! Return advised")
    horizontal = p.get("GF_MAX_HOR_DIST", 0.0)
    vertical = p.get("GF_MAX_VER_DIST", 0.0)
    if (horizontal > 0 and i.distance_from_home_m > horizontal) or (
        vertical > 0 and i.height_above_home_m > vertical
    ):
        action = _PX4_GF.get(int(p.get("GF_ACTION", 0)), Action.NONE)
        if action is not Action.NONE:
            out["geofence"] = (action, "Geofence breached")
    return out


def _ardupilot_conditions(i: FailsafeInputs, p: ParamsView) -> dict[str, tuple[Action, str]]:
    out: dict[str, tuple[Action, str]] = {}
    enable = int(p["FS_GCS_ENABLE"])
    if enable != 0 and not isnan(i.last_gcs_s) and i.now_s - i.last_gcs_s > p["FS_GCS_TIMEOUT"]:
        action = _AP_GCS.get(enable, Action.RTL)
        if int(p["FS_OPTIONS"]) & 4 and i.mode is Mode.GUIDED:  # continue in GUIDED
            action = Action.WARN
        out["gcs"] = (action, "GCS Failsafe")
    crt_mah, low_mah = p["BATT_CRT_MAH"], p["BATT_LOW_MAH"]
    crt_v, low_v = p["BATT_CRT_VOLT"], p["BATT_LOW_VOLT"]
    if (crt_mah > 0 and i.battery_remaining_mah < crt_mah) or (
        crt_v > 0 and i.battery_voltage_v < crt_v
    ):
        out["battery_critical"] = (
            _AP_BATT.get(int(p["BATT_FS_CRT_ACT"]), Action.WARN),
            "Battery 1 is critical",
        )
    elif (low_mah > 0 and i.battery_remaining_mah < low_mah) or (
        low_v > 0 and i.battery_voltage_v < low_v
    ):
        out["battery_low"] = (
            _AP_BATT.get(int(p["BATT_FS_LOW_ACT"]), Action.WARN),
            "Battery 1 is low",
        )
    if p.get("FENCE_ENABLE", 0.0) != 0:
        kinds = int(p["FENCE_TYPE"])
        over_alt = bool(kinds & 1) and i.height_above_home_m > p["FENCE_ALT_MAX"]
        outside = bool(kinds & 2) and i.distance_from_home_m > p["FENCE_RADIUS"]
        if over_alt or outside:
            what = "Max Alt" if over_alt and not outside else "Circle"
            action = _AP_FENCE.get(int(p["FENCE_ACTION"]), Action.RTL)
            out["fence"] = (action, f"Fence Breach: {what}")
    return out
