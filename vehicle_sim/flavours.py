"""The registry of simulated firmwares: ``--flavor NAME`` -> its :class:`Flavour`.

Each firmware is one module of ``vehicle_sim/firmware/``; a new one is that module plus
its line here. The flavour-neutral names (:class:`Mode`, the mode sets) live in
:mod:`vehicle_sim.flavour` and are re-exported for callers that only need those.
"""

from __future__ import annotations

from vehicle_sim.firmware.ardupilot import ARDUPILOT
from vehicle_sim.firmware.px4 import PX4
from vehicle_sim.flavour import MANUAL_MODES, POSITION_MODES, Flavour, Mode, Speeds

FLAVOURS: dict[str, Flavour] = {"px4": PX4, "ardupilot": ARDUPILOT}


def register(flavour: Flavour) -> None:
    """Offer ``flavour`` as ``--flavor NAME`` (a firmware module outside this package)."""
    FLAVOURS[flavour.name] = flavour


__all__ = [
    "ARDUPILOT",
    "FLAVOURS",
    "MANUAL_MODES",
    "POSITION_MODES",
    "PX4",
    "Flavour",
    "Mode",
    "Speeds",
    "register",
]
