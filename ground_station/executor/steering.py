"""Per-step decisions of the executor, as pure functions of the planner's state and what
the vehicles reported: the setpoint target of each vehicle, whether a finished chain has
settled.

**Range keeping.** The planner puts a UAV's points within R_C of its predecessor node
(most of them *on* it: F4 is smallest there), and a kinematic UAV stops on a point. A
real one does not: at 12 m/s it needs 18 m to stop at 4 m/s^2, so it overshoots the
last point of its exploration beyond the radio's reach, and with a real network it is
cut off at its node. So every flying UAV that is inside ``keep_m`` of its predecessor
(the station the predecessor holds, and where it was last seen) is kept inside: the component of its
commanded velocity that points away from the predecessor is at most
``sqrt(2 a d)``, ``d`` the distance left to ``keep_m`` from where it will be when the
command takes effect (its position advanced by its velocity over the position's age plus
a control period), ``a`` :data:`KEEP_BRAKE_MPS2` (a third of vehicle_sim's and half of
PX4's default acceleration): the whole command is scaled down to that, so that it stays
a velocity the clearance filter allowed. ``keep_m`` is the radio's reach (R_C plus
``radio.range_margin_m``) less ``ExecutorParams.keep_margin_m`` (GPS noise and hover
error).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.setpoints import Target, carrot
from planner import (
    Command,
    DeploymentState,
    Phase,
    ned_to_enu,
)

FloatArray = npt.NDArray[np.float64]
KEEP_BRAKE_MPS2 = 1.5  # the deceleration range keeping counts on


def targets_for(
    state: DeploymentState,
    commands: Sequence[Command],
    by_uav: Mapping[int, FleetVehicle],
    stations: Mapping[int, FloatArray],
    *,
    now_s: float,
    lead_s: float,
    stale_after_s: float,
    keep_m: float = math.inf,
    lag_s: float = 0.0,
) -> list[Target]:
    """One target per airborne vehicle still in the mission: a UAV not dispatched yet
    hovers at its own station (over its home, not at the base where the planner puts
    it: the spares would all fly to one point); a relay holds its station (its node, kept
    inside the constraints); a flying UAV gets its carrot, or holds where it was last
    seen while its position is stale."""
    targets: list[Target] = []
    for cmd in commands:
        v = by_uav.get(cmd.uav_id)
        if v is None or v.lost or not v.airborne:
            continue
        u = state.uav(cmd.uav_id)
        here = v.position_m
        if u.phase is Phase.UNASSIGNED:
            assert v.station_m is not None
            targets.append(Target(v.sysid, v.station_m))
        elif cmd.hold:
            targets.append(Target(v.sysid, stations.get(cmd.uav_id, cmd.goal_m)))
        elif here is None or now_s - v.last_fix_s > stale_after_s:
            targets.append(Target(v.sysid, here if here is not None else cmd.goal_m))
        else:
            velocity = cmd.velocity_mps
            if math.isfinite(keep_m):
                seen = v.latest().velocity_ned_mps
                moving = np.array(ned_to_enu(*seen)) if seen else velocity
                ahead = here + moving * (lag_s + max(0.0, now_s - v.last_fix_s))
                for anchor in predecessors(state, cmd.uav_id, by_uav, stations):
                    velocity = keep_in_range(velocity, here, ahead, anchor, keep_m)
            c = carrot(here, velocity, lead_s)
            targets.append(Target(v.sysid, c.position_m, c.velocity_mps))
    return targets


def predecessors(
    state: DeploymentState,
    uav_id: int,
    by_uav: Mapping[int, FleetVehicle],
    stations: Mapping[int, FloatArray],
) -> list[FloatArray]:
    """Where the node before ``uav_id``'s own (the one it explores from, or the one before
    the node it flies to take over) is: its station and where its UAV was last seen; the
    base station for the first node."""
    index = state.uav(uav_id).chain_index - 1
    if index <= 0:
        return [state.config.base_m]
    if index > len(state.nodes_m):
        return []
    owner = state.node_owner[index - 1]
    out = [stations.get(owner, state.nodes_m[index - 1]) if owner else state.nodes_m[index - 1]]
    v = by_uav.get(owner) if owner is not None else None
    if v is not None and not v.lost and v.position_m is not None:
        out.append(v.position_m)
    return out


def keep_in_range(
    velocity_mps: FloatArray,
    here_m: FloatArray,
    ahead_m: FloatArray,
    anchor_m: FloatArray,
    keep_m: float,
) -> FloatArray:
    """``velocity_mps`` scaled down so that a UAV inside ``keep_m`` of ``anchor_m`` can
    still stop inside (``ahead_m``: where it will be when the command takes effect)."""
    offset = here_m - anchor_m
    r = float(np.linalg.norm(offset))
    if r > keep_m or r < 1e-6:
        return velocity_mps  # not inside (yet): the planner brings it in
    outward = float(velocity_mps @ offset) / r
    if outward <= 0.0:
        return velocity_mps
    left = keep_m - float(np.linalg.norm(ahead_m - anchor_m))
    allowed = math.sqrt(2.0 * KEEP_BRAKE_MPS2 * left) if left > 0 else 0.0
    if outward <= allowed:
        return velocity_mps
    scaled: FloatArray = velocity_mps * (allowed / outward)
    return scaled


def settled(
    state: DeploymentState,
    by_uav: Mapping[int, FleetVehicle],
    stations: Mapping[int, FloatArray],
    tolerance_m: float,
) -> bool:
    """Every relay still flying is at its station, nearly still (the report measures it)."""
    for owner in state.node_owner:
        if owner is None:
            continue
        v = by_uav.get(owner)
        if v is None or v.lost:
            continue
        here, station = v.position_m, stations.get(owner)
        vel = v.latest().velocity_ned_mps
        if here is None or station is None or vel is None:
            return False
        gap = float(np.linalg.norm(here - station))
        if gap > tolerance_m or math.hypot(vel[0], vel[1]) > tolerance_m:
            return False
    return True


def regain_targets(targets: list[Target], vehicles: Sequence[FleetVehicle]) -> list[Target]:
    """A vehicle being taken back under control after a broken chain holds where it is
    (a setpoint stream, which PX4's OFFBOARD needs before it is entered), or, taking off
    again after its failsafe landed it, climbs to its hover station over its home."""
    regaining = {v.sysid: v for v in vehicles if v.regain.active and not v.lost}
    if not regaining:
        return targets
    out = [t for t in targets if t.sysid not in regaining]
    for v in regaining.values():
        here = v.position_m
        if v.regain.taking_off:
            continue  # its take-off sequence streams its own setpoint
        if v.regain.relaunch and v.station_m is not None:
            out.append(Target(v.sysid, v.station_m))
        elif here is not None:
            out.append(Target(v.sysid, here))
    return out
