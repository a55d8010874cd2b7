"""PX4 to the ground station: its modes, DO_SET_MODE, parameters and pre-flight rules.

PX4 packs its mode into custom_mode as ``main_mode << 16 | sub_mode << 24``
(``px4_custom_mode.h``); names follow QGroundControl's ("AUTO.LOITER", "OFFBOARD").
Integer parameters travel as their bytes in PARAM_VALUE's float; NAV_TAKEOFF's altitude
is AMSL; a vehicle gets airborne by streaming setpoints, OFFBOARD, arming.
The lost-link failsafe is NAV_DLL_ACT after COM_DL_LOSS_T, with COM_OBL_RC_ACT after
COM_OF_LOSS_T for a lost offboard stream; the geofence is GF_MAX_HOR_DIST /
GF_MAX_VER_DIST from home with GF_ACTION (PX4 parameter reference, v1.14).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from ground_station.links.flavour import (
    DROPS,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    AirborneStep,
    Flavour,
    FlavourStrategy,
    GcsLossOutcome,
    ModeCodec,
    SpeedLimits,
    named,
)

MAV_AUTOPILOT_PX4 = 12

PX4_MAIN_AUTO = 4
PX4_MAIN_OFFBOARD = 6

PX4_MODES: Mapping[tuple[int, int], str] = {
    (1, 0): "MANUAL",
    (2, 0): "ALTCTL",
    (3, 0): "POSCTL",
    (3, 1): "POSCTL.ORBIT",
    (3, 2): "POSCTL.SLOW",
    (4, 1): "AUTO.READY",
    (4, 2): "AUTO.TAKEOFF",
    (4, 3): "AUTO.LOITER",
    (4, 4): "AUTO.MISSION",
    (4, 5): "AUTO.RTL",
    (4, 6): "AUTO.LAND",
    (4, 7): "AUTO.RTGS",
    (4, 8): "AUTO.FOLLOW_TARGET",
    (4, 9): "AUTO.PRECLAND",
    (4, 10): "AUTO.VTOL_TAKEOFF",
    (5, 0): "ACRO",
    (6, 0): "OFFBOARD",
    (7, 0): "STABILIZED",
    (8, 0): "RATTITUDE",
    (9, 0): "SIMPLE",
    (10, 0): "TERMINATION",
}
# Short names people type, for set_mode("LOITER") on either autopilot.
PX4_ALIASES: Mapping[str, str] = {
    "HOLD": "AUTO.LOITER",
    "LOITER": "AUTO.LOITER",
    "MISSION": "AUTO.MISSION",
    "AUTO": "AUTO.MISSION",
    "RTL": "AUTO.RTL",
    "LAND": "AUTO.LAND",
    "TAKEOFF": "AUTO.TAKEOFF",
    "POSITION": "POSCTL",
    "ALTITUDE": "ALTCTL",
    "STABILIZE": "STABILIZED",
}

NAV_DLL_ACT = {0: "Disabled", 1: "Hold", 2: "Return", 3: "Land", 5: "Terminate", 6: "Disarm"}
COM_OBL_RC_ACT = {0: "Position", 1: "Altitude", 2: "Manual", 3: "Return", 4: "Land", 5: "Hold",
                  6: "Terminate", 7: "Disarm"}  # fmt: skip
GF_ACTION = {0: "None", 1: "Warning", 2: "Hold", 3: "Return", 4: "Terminate", 5: "Land"}


def _table(vehicle_type: int) -> Mapping[int, str]:
    return {(main << 16) | (sub << 24): name for (main, sub), name in PX4_MODES.items()}


def _mode_name(custom_mode: int, vehicle_type: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MODES.get((main, sub)) or PX4_MODES.get((main, 0))
    return name if name is not None else f"UNKNOWN({main}.{sub})"


_CODES = {name: code for code, name in PX4_MODES.items()}


def _mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    main, sub = _CODES[name]
    # MAVSDK sends base mode CUSTOM_MODE_ENABLED | SAFETY_ARMED-as-is (129 when armed).
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return (float(base), float(main), float(sub))


@dataclass(frozen=True, slots=True)
class Px4Strategy(FlavourStrategy):
    def failsafe_problem(self, values: Mapping[str, float], gcs_sysid: int) -> str | None:
        dll, obl, dll_t = values["NAV_DLL_ACT"], values["COM_OBL_RC_ACT"], values["COM_DL_LOSS_T"]
        if dll == 0:
            return "NAV_DLL_ACT 0: a lost link does nothing; set it (2 = Return)"
        if dll in (5, 6):
            return f"NAV_DLL_ACT {named(NAV_DLL_ACT, dll)} {DROPS}"
        if obl in (6, 7):
            return f"COM_OBL_RC_ACT {named(COM_OBL_RC_ACT, obl)} {DROPS}"
        if not dll_t > 0:
            return f"COM_DL_LOSS_T {dll_t:g} s: must be positive"
        return None

    def failsafe_summary(self, values: Mapping[str, float]) -> str:
        dll, obl = values["NAV_DLL_ACT"], values["COM_OBL_RC_ACT"]
        dll_t, of_t = values["COM_DL_LOSS_T"], values["COM_OF_LOSS_T"]
        return (f"NAV_DLL_ACT {named(NAV_DLL_ACT, dll)} after COM_DL_LOSS_T {dll_t:g} s; "
                f"COM_OBL_RC_ACT {named(COM_OBL_RC_ACT, obl)} after COM_OF_LOSS_T "
                f"{of_t:g} s")  # fmt: skip

    def speed_limits(self, values: Mapping[str, float]) -> SpeedLimits | None:
        # OFFBOARD's position control runs within MPC_XY_VEL_MAX and MPC_Z_VEL_MAX_UP / _DN
        return SpeedLimits(values["MPC_XY_VEL_MAX"], values["MPC_Z_VEL_MAX_UP"],
                           values["MPC_Z_VEL_MAX_DN"])  # fmt: skip

    def gcs_loss_outcome(self, values: Mapping[str, float]) -> GcsLossOutcome | None:
        # a relay holds in AUTO.LOITER, where NAV_DLL_ACT decides (Commander's datalink
        # loss failsafe); no setpoint stream is lost, so COM_OBL_RC_ACT does not apply
        dll, after = int(values["NAV_DLL_ACT"]), f"after {values['COM_DL_LOSS_T']:g} s"
        outcomes = {
            1: ("hold where it is", False),
            2: (f"return at {values['RTL_RETURN_ALT']:g} m", False),
            3: ("land where it is", True),
        }
        return GcsLossOutcome.of(outcomes, dll, after)

    def fence_action_name(self, action: float | int) -> str:
        return named(GF_ACTION, action)

    def fence_action_problem(self, action: float | int) -> str | None:
        if action in (0, 1):
            return f"GF_ACTION {named(GF_ACTION, action)}: a breach does nothing"
        if action == 4:
            return f"GF_ACTION {named(GF_ACTION, action)} {DROPS}"
        return None

    def fence_settings(
        self, ceiling_m: float, reach_m: float, read: Mapping[str, float | int]
    ) -> tuple[tuple[str, float], ...]:
        return (("GF_MAX_VER_DIST", ceiling_m), ("GF_MAX_HOR_DIST", reach_m))


PX4 = Px4Strategy(
    flavour=Flavour.PX4,
    modes=ModeCodec(_table, _mode_name, _mode_command, PX4_ALIASES),
    bytewise_params=True,
    takeoff_alt_is_amsl=True,
    mission_home_placeholder=False,
    land_mode="AUTO.LAND",
    rtl_mode="AUTO.RTL",
    hold_mode="AUTO.LOITER",
    setpoint_mode="OFFBOARD",
    airborne_sequence=(
        AirborneStep.HOLD_SETPOINT,
        AirborneStep.WARM_UP_SETPOINTS,
        AirborneStep.SET_SETPOINT_MODE,
        AirborneStep.ARM,
        AirborneStep.WAIT_ALTITUDE,
    ),
    display_name="PX4",
    failsafe_params=(
        "NAV_DLL_ACT",
        "COM_DL_LOSS_T",
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "RTL_RETURN_ALT",
    ),
    fence_action_param="GF_ACTION",
    mavsdk_hold_call=True,
    speed_params=("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN"),
)
