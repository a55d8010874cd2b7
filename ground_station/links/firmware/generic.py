"""Any other MAVLink autopilot: named, never commanded (its modes are unknown)."""

from __future__ import annotations

from collections.abc import Mapping

from ground_station.links.flavour import Flavour, FlavourStrategy, ModeCodec


def _table(vehicle_type: int) -> Mapping[int, str]:
    return {}


def _mode_name(custom_mode: int, vehicle_type: int) -> str:
    return f"CUSTOM({custom_mode})"


def _mode_command(name: str, vehicle_type: int, armed: bool) -> tuple[float, ...]:
    raise ValueError("modes of a generic autopilot are unknown")


GENERIC = FlavourStrategy(
    flavour=Flavour.GENERIC,
    modes=ModeCodec(_table, _mode_name, _mode_command, {}),
    bytewise_params=False,
    takeoff_alt_is_amsl=False,
    mission_home_placeholder=False,
    land_mode="",
    rtl_mode="",
    hold_mode="",
    setpoint_mode="",
    airborne_sequence=(),
)
