"""The registry of firmware families: HEARTBEAT.autopilot -> its :class:`FlavourStrategy`.

Each family is one module of ``ground_station/links/firmware/``; a new one is that
module plus its line in ``STRATEGY_BY_AUTOPILOT`` (or a :func:`register` call). Any
other autopilot gets :data:`GENERIC`, which names modes but commands nothing.
"""

from __future__ import annotations

from ground_station.links.firmware.ardupilot import ARDUPILOT
from ground_station.links.firmware.generic import GENERIC
from ground_station.links.firmware.px4 import MAV_AUTOPILOT_PX4, PX4
from ground_station.links.flavour import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_PARAM_TYPE_REAL32,
    AirborneStep,
    Flavour,
    FlavourStrategy,
    ModeCodec,
)
from ground_station.links.names import MAV_AUTOPILOT_ARDUPILOTMEGA

STRATEGY_BY_AUTOPILOT: dict[int, FlavourStrategy] = {
    MAV_AUTOPILOT_PX4: PX4,
    MAV_AUTOPILOT_ARDUPILOTMEGA: ARDUPILOT,
}


def register(autopilot: int, strategy: FlavourStrategy) -> None:
    """Fly autopilots of MAV_AUTOPILOT ``autopilot`` with ``strategy`` from now on."""
    STRATEGY_BY_AUTOPILOT[autopilot] = strategy


def strategy_for_autopilot(autopilot: int) -> FlavourStrategy:
    """HEARTBEAT.autopilot -> strategy (GENERIC for anything else)."""
    return STRATEGY_BY_AUTOPILOT.get(autopilot, GENERIC)


def strategy_for(flavour: Flavour) -> FlavourStrategy:
    """The strategy a tracker chose for a vehicle whose Telemetry says ``flavour``."""
    for strategy in STRATEGY_BY_AUTOPILOT.values():
        if strategy.flavour is flavour:
            return strategy
    return GENERIC


def mode_name(autopilot: int, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
    """The flight mode of a HEARTBEAT, named by its firmware's table: the one name the
    executor, MQTT, replay and tlog reports all show."""
    return strategy_for_autopilot(autopilot).heartbeat_mode(base_mode, custom_mode, vehicle_type)


__all__ = [
    "ARDUPILOT",
    "GENERIC",
    "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED",
    "MAV_PARAM_TYPE_REAL32",
    "PX4",
    "STRATEGY_BY_AUTOPILOT",
    "AirborneStep",
    "Flavour",
    "FlavourStrategy",
    "ModeCodec",
    "mode_name",
    "register",
    "strategy_for",
    "strategy_for_autopilot",
]
