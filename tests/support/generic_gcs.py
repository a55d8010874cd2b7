"""The ground station's side of the test-only generic firmware (support/generic_sim.py):
its mode table, bytewise parameters and the ArduCopter-like rules it flies by.
``register()`` makes HEARTBEATs of MAV_AUTOPILOT_GENERIC use it; ``unregister()`` puts
the default back."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from ground_station.links.firmware.ardupilot import ARDUPILOT
from ground_station.links.firmware.generic import GENERIC as DEFAULT
from ground_station.links.flavour import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Flavour, ModeCodec
from ground_station.links.flavours import STRATEGY_BY_AUTOPILOT
from ground_station.links.flavours import register as register_strategy

MAV_AUTOPILOT_GENERIC = 0
MODES: Mapping[int, str] = {
    0: "STABILIZE",
    1: "LOITER",
    2: "GUIDED",
    3: "LAND",
    4: "RTL",
    5: "AUTO",
    6: "ALT_HOLD",
    7: "POSHOLD",
    8: "BRAKE",
}
_NUMBERS = {name: number for number, name in MODES.items()}


def _table(vehicle_type: int) -> Mapping[int, str]:
    return MODES


def _mode_name(custom_mode: int, vehicle_type: int) -> str:
    return MODES.get(custom_mode, f"UNKNOWN({custom_mode})")


def _mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    return (float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(_NUMBERS[name]), 0.0)


GENERIC = replace(
    ARDUPILOT,
    flavour=Flavour.GENERIC,
    modes=ModeCodec(_table, _mode_name, _mode_command, {"HOLD": "LOITER", "MISSION": "AUTO"}),
    bytewise_params=True,
    display_name="a generic MAVLink autopilot (tests)",
)


def register() -> None:
    register_strategy(MAV_AUTOPILOT_GENERIC, GENERIC)


def unregister() -> None:
    STRATEGY_BY_AUTOPILOT.pop(MAV_AUTOPILOT_GENERIC, None)
    assert STRATEGY_BY_AUTOPILOT.get(MAV_AUTOPILOT_GENERIC, DEFAULT) is DEFAULT
