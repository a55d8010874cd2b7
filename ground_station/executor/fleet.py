"""The fleet: which system ids fly the mission, as which planner UAV, and what we know of each.

Discovery listens on every ``--vehicle`` endpoint until the mission's ``uav.count``
autopilots have sent a HEARTBEAT. The planner numbers its UAVs 1..N and dispatches
them in that order; the fleet gives number 1 to the vehicle whose home lies furthest
towards the destination, 2 to the next, and so on, so that each UAV that leaves the
base flies away from the spares still hovering there instead of across them (the
planner's separation keeping ignores UAVs that have not been dispatched yet).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ground_station.links import LinkTimeoutError, Telemetry, VehicleLink
from ground_station.links.flavour import SpeedLimits

FloatArray = npt.NDArray[np.float64]
log = logging.getLogger(__name__)
DISCOVERY_POLL_S = 0.05  # wall seconds between looks at the endpoints while discovering


class FleetError(Exception):
    """The fleet is not what the mission needs (too few vehicles, duplicate system ids)."""


@dataclass(slots=True)
class ModeWatch:
    """Whether the vehicle stays in the mode the executor commands it in (observe.py,
    commands.py)."""

    control_mode: str | None = None  # the mode it flies the mission in, once it does
    slipped: bool = False  # out of that mode for longer than the grace period
    out_of_mode_s: float | None = None  # mission time it left that mode
    recovering: bool = False  # a switch back is under way
    recoveries: int = 0  # switches back tried so far


@dataclass(slots=True)
class Regain:
    """A vehicle cut off from the chain (chain_watch.py) and taken back (commands.py)."""

    cut_off_s: float | None = None  # mission time the chain lost it
    active: bool = False  # heard again: being taken back under control
    since_s: float | None = None  # mission time it was heard again
    taking_off: bool = False  # it landed meanwhile and is climbing again: no setpoints
    relaunch: bool = False  # back in control on the ground: the executor lifts it
    failed: str | None = None  # why taking it back failed, once it has


@dataclass(slots=True, eq=False)
class FleetVehicle:
    """One vehicle of the mission and the executor's bookkeeping about it."""

    sysid: int
    link: VehicleLink  # PymavlinkLink or MavsdkLink in the field, a fake in unit tests
    endpoint: str
    endpoint_index: int = 0  # which --vehicle endpoint it answered on
    uav_id: int = 0  # the planner's number, given by assign_uav_ids
    home_m: FloatArray | None = None  # mission frame
    station_m: FloatArray | None = None  # where it hovers until dispatched
    airborne: bool = False
    lost: bool = False
    lost_reason: str = ""
    last_boot_ms: int | None = None  # GLOBAL_POSITION_INT time of the last fix used
    last_fix_s: float = -math.inf  # mission clock time that fix arrived
    setpoints: int = 0
    position_m: FloatArray | None = None  # mission frame, from its last fix used
    mode_watch: ModeWatch = field(default_factory=ModeWatch)
    regain: Regain = field(default_factory=Regain)
    # what asking for the telemetry streams gave, stream -> why refused (None: accepted);
    # None until asked (the pre-flight gate asks first, the executor then does not again)
    streams: dict[str, str | None] | None = None
    # the speeds its position controller flies at most (read from it before take-off;
    # None: not known, the feed-forward goes as the planner asks)
    limits: SpeedLimits | None = None

    @property
    def label(self) -> str:
        return f"UAV {self.uav_id} (sysid {self.sysid})" if self.uav_id else f"sysid {self.sysid}"

    def latest(self) -> Telemetry:
        return self.link.latest()


@dataclass(frozen=True, slots=True)
class Discovered:
    """A system id heard on one endpoint."""

    sysid: int
    endpoint_index: int


async def discover(
    connections: Sequence[Any],
    count: int,
    *,
    timeout_s: float,
    sysids: Sequence[int] | None = None,
) -> list[Discovered]:
    """Wait (``timeout_s`` wall seconds) until the fleet's autopilots have been heard.

    ``connections`` are open ``LinkConnection`` objects (``vehicles()`` lists the system
    ids each has heard). With ``sysids`` (an explicit fleet) exactly those are adopted and
    any other system id is ignored (one warning each); without, the ``count`` lowest heard.
    A system id heard on two endpoints (a stray or spoofed HEARTBEAT on the other one) is
    never a reason to abort: the endpoint that has carried most of its frames is taken,
    with a warning. FleetError if the fleet is not heard in time.
    """
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    wanted = None if sysids is None else tuple(sysids)
    warned: set[tuple[int, ...]] = set()
    while True:
        heard: dict[int, list[int]] = {}
        for index, conn in enumerate(connections):
            for sysid in conn.vehicles():
                heard.setdefault(sysid, []).append(index)
        if wanted is None:
            fleet = sorted(heard)[:count]
        else:
            strangers = tuple(sorted(set(heard) - set(wanted)))
            if strangers and strangers not in warned:
                warned.add(strangers)
                log.warning("ignoring system id(s) %s: not in the fleet %s",
                            ", ".join(map(str, strangers)), list(wanted))  # fmt: skip
            fleet = [s for s in wanted if s in heard]
        if len(fleet) >= (count if wanted is None else len(wanted)):
            return [Discovered(s, _endpoint_of(connections, s, heard[s])) for s in fleet]
        if loop.time() >= deadline:
            names = ", ".join(str(s) for s in sorted(heard)) or "none"
            where = ", ".join(_name(connections, i) for i in range(len(connections)))
            expected = f"{count} vehicles" if wanted is None else f"fleet {list(wanted)}"
            raise FleetError(
                f"heard {len(fleet)} of the mission's {expected} within {timeout_s:g} s "
                f"(system ids: {names}) on {where}"
            )
        await asyncio.sleep(DISCOVERY_POLL_S)


def _endpoint_of(connections: Sequence[Any], sysid: int, indices: list[int]) -> int:
    """The endpoint a system id answers on; of several, the one with most of its frames."""
    if len(indices) == 1:
        return indices[0]

    def frames(index: int) -> int:
        telemetry_of = getattr(connections[index], "telemetry_of", None)
        return 0 if telemetry_of is None else int(telemetry_of(sysid).link.received)

    best = max(indices, key=frames)
    log.warning("system id %d answers on %s; flying it on %s, where most of its frames come "
                "from", sysid, " and ".join(_name(connections, i) for i in indices),
                _name(connections, best))  # fmt: skip
    return best


def _name(connections: Sequence[Any], index: int) -> str:
    return str(getattr(connections[index], "endpoint", f"endpoint {index + 1}"))


async def wait_positions(
    vehicles: Sequence[FleetVehicle], *, timeout_s: float
) -> dict[int, LinkTimeoutError]:
    """Wait until every vehicle reports a position and a home; failures by sysid."""

    def ready(t: Telemetry) -> bool:
        return t.position is not None and t.home is not None

    async def one(v: FleetVehicle) -> None:
        await v.link.wait_until(ready, timeout_s=timeout_s, what="position and home known")

    results = await asyncio.gather(*(one(v) for v in vehicles), return_exceptions=True)
    failed: dict[int, LinkTimeoutError] = {}
    for v, r in zip(vehicles, results, strict=True):
        if isinstance(r, LinkTimeoutError):
            failed[v.sysid] = r
        elif isinstance(r, BaseException):
            raise r
    return failed


def assign_uav_ids(
    vehicles: Sequence[FleetVehicle], base_m: FloatArray, target_m: FloatArray
) -> list[FleetVehicle]:
    """Number the vehicles 1..N, furthest towards the destination first (by home).

    Vehicles without a home go last, by system id. Returns them in planner order.
    """
    direction = np.asarray(target_m[:2] - base_m[:2], dtype=np.float64)
    norm = float(np.hypot(direction[0], direction[1]))
    unit = direction / norm if norm > 0 else np.array([1.0, 0.0])

    def key(v: FleetVehicle) -> tuple[int, float, int]:
        if v.home_m is None:
            return (1, 0.0, v.sysid)
        ahead = float((v.home_m[:2] - base_m[:2]) @ unit)
        return (0, -round(ahead, 3), v.sysid)

    ordered = sorted(vehicles, key=key)
    for i, v in enumerate(ordered, start=1):
        v.uav_id = i
    return ordered
