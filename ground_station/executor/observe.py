"""Live telemetry -> the planner's observations (through planner.geo, the one frame module).

A vehicle is observed at its latest GLOBAL_POSITION_INT, converted to the mission frame
(x east, y north, z AMSL), with its NED velocity turned into ENU. It is *lost* -- an
``Observation(available=False)``, which the planner takes as final -- when

* its HEARTBEAT has been silent longer than the heartbeat timeout, and so have its
  positions (a dead radio; a few lost heartbeats among arriving positions are not),
* no new position fix has come for that long while it still sends heartbeats,
* it disarmed in flight (a crash, a kill switch), or
* it left the mode that takes our setpoints (OFFBOARD, GUIDED) for a return or a landing
  (a failsafe: battery, geofence, data link), or for any other mode and did not come back
  within the mode grace time. A vehicle that merely dropped into a hold mode (PX4 holds
  when the setpoint stream pauses for a second) is *slipped*: the executor asks it back.

Ages are in simulated seconds: the links run on the mission clock. At a speedup S, a
scheduling hiccup of d wall seconds in the fleet's process looks like S d seconds of
radio silence, so a silence also has to last ``min_silence_wall_s`` of wall time (0.25 s:
nothing in the field, 5 s of mission time at 20x) before it counts.

When *every* vehicle falls silent at once, the ground station has lost its own link (a
radio unplugged, its host stalled), not the fleet: that is an *outage*, during which no
vehicle is given up, until it has lasted ``outage_timeout_s``. A single vehicle fleet
has no such evidence and is judged alone.

A silence is only a candidate loss (``Loss.silent``): whether the vehicle is lost or only
cut off beyond a broken chain is the executor's call (chain_watch.py). A vehicle cut
off is not judged here at all (``Observation(contact=False)`` at its last position);
one being taken back under control after it (``regain.active``) is judged only
for silence, since its failsafe has put it in a hold, a return or on the ground.
A lost vehicle that still reports keeps its position up to date (the planner keeps
clear of it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ground_station.executor.fleet import FleetVehicle
from ground_station.links import Telemetry
from planner import LocalFrame, Observation, ned_to_enu

MODE_GRACE_S = 10.0  # a vehicle may be out of its setpoint mode this long (sim s)
# Modes a failsafe picks to end a flight: a vehicle in one of them has left the mission.
_HOMING = ("RTL", "LAND", "RETURN")


@dataclass(frozen=True, slots=True)
class Loss:
    """A vehicle that became unavailable at this step, and why; ``silent``: nothing heard
    of it (lost or cut off: the executor decides, ``vehicle.lost`` is not set yet)."""

    vehicle: FleetVehicle
    reason: str
    silent: bool = False


@dataclass(frozen=True, slots=True)
class ObserveParams:
    heartbeat_timeout_s: float = 5.0
    mode_grace_s: float = MODE_GRACE_S
    speedup: float = 1.0
    min_silence_wall_s: float = 0.25
    outage_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("heartbeat_timeout_s", "mode_grace_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value}")


def loss_reason(
    v: FleetVehicle, snap: Telemetry, now_s: float, params: ObserveParams
) -> str | None:
    """Why ``v`` must be given up now, or None while it is fine (``v.mode_watch.slipped``
    says whether it is out of its setpoint mode, to be asked back)."""
    age = snap.heartbeat_age_s
    limit = params.heartbeat_timeout_s
    if snap.time_boot_ms is not None and snap.time_boot_ms != v.last_boot_ms:
        v.last_boot_ms = snap.time_boot_ms
        v.last_fix_s = now_s
    silent = now_s - v.last_fix_s
    # silent means no HEARTBEAT *and* no position: a vehicle whose 10 Hz positions still
    # come has lost a few 1 Hz heartbeats to the radio, not its link
    if age is None or (
        age > limit and silent > limit and age >= params.min_silence_wall_s * params.speedup
    ):
        if age is None:
            return f"no HEARTBEAT ever (timeout {limit:g} s)"
        return f"no HEARTBEAT for {age:.1f} s, no position for {silent:.1f} s (timeout {limit:g} s)"
    if v.airborne and silent > limit and silent >= params.min_silence_wall_s * params.speedup:
        return f"no position for {silent:.1f} s (timeout {limit:g} s)"
    if v.regain.active:  # its failsafe's mode, or landed: commands.py takes it back
        return None
    if v.airborne and not snap.armed:
        return "disarmed in flight"
    control_mode = v.mode_watch.control_mode
    v.mode_watch.slipped = False
    if v.airborne and control_mode and snap.mode != control_mode:
        mode = snap.mode or "?"
        if any(word in mode for word in _HOMING):
            return f"switched from {control_mode} to {mode} (a failsafe)"
        if v.mode_watch.out_of_mode_s is None:
            v.mode_watch.out_of_mode_s = now_s
        since = v.mode_watch.out_of_mode_s
        if now_s - since > params.mode_grace_s:
            return f"left {control_mode} for {mode} and did not come back"
        v.mode_watch.slipped = True
    else:
        v.mode_watch.out_of_mode_s = None
    return None


def outage_s(snaps: Sequence[Telemetry], params: ObserveParams) -> float | None:
    """How long every vehicle has been silent, if all of them (two or more) are; else None."""
    ages = [s.heartbeat_age_s for s in snaps]
    if len(ages) < 2 or any(a is None or a <= params.heartbeat_timeout_s for a in ages):
        return None
    return min(a for a in ages if a is not None)


def observe(
    vehicles: Sequence[FleetVehicle],
    frame: LocalFrame,
    now_s: float,
    params: ObserveParams,
    *,
    judge: bool = True,
) -> tuple[list[Observation], list[Loss], float | None]:
    """Observations of every vehicle (lost ones as unavailable), the new losses, and the
    duration of an outage of the whole fleet (None: no outage). ``judge=False`` gives up
    no vehicle this time (the caller's own loop was late: the news may be unread yet)."""
    observations: list[Observation] = []
    losses: list[Loss] = []
    fixes: list[tuple[FleetVehicle, Telemetry]] = []
    live = [v for v in vehicles if not v.lost]
    snaps = {v.sysid: v.latest() for v in live}
    outage = outage_s(list(snaps.values()), params)
    if outage is not None and outage > params.outage_timeout_s:
        outage = None  # too long for a glitch of ours: judge every vehicle as it is
    if outage is not None:
        judge = False
    for v in live:
        snap = snaps[v.sysid]
        if v.regain.cut_off_s is not None:
            continue  # beyond a broken chain: chain_watch.py waits for it
        reason = loss_reason(v, snap, now_s, params)
        if reason is not None and judge:
            silent = reason.startswith("no ")
            if not silent:
                v.lost, v.lost_reason = True, reason
            losses.append(Loss(v, reason, silent=silent))
            continue
        if snap.position is not None and outage is None:
            fixes.append((v, snap))
    for v in vehicles:
        zero = np.zeros(3)
        if v.lost:
            pos = v.latest().position
            if pos is not None:  # still heard: the planner keeps clear of where it is
                v.position_m = np.array(frame.to_mission(pos.lat_deg, pos.lon_deg, pos.alt_amsl_m))
            down = v.latest().armed is False  # disarmed: it cannot hover in anyone's way
            observations.append(
                Observation(v.uav_id, _last_position(v), zero, available=False, flying=not down)
            )
        elif v.regain.cut_off_s is not None or v.regain.active:
            observations.append(Observation(v.uav_id, _last_position(v), zero, contact=False))
    for v, snap in fixes:
        pos = snap.position
        if pos is not None and v.regain.active:
            v.position_m = np.array(frame.to_mission(pos.lat_deg, pos.lon_deg, pos.alt_amsl_m))
        elif pos is not None:
            position = np.array(frame.to_mission(pos.lat_deg, pos.lon_deg, pos.alt_amsl_m))
            velocity = np.array(ned_to_enu(*(snap.velocity_ned_mps or (0.0, 0.0, 0.0))))
            v.position_m = position
            observations.append(Observation(v.uav_id, position, velocity))
    return observations, losses, outage


def _last_position(v: FleetVehicle) -> np.ndarray:
    last = v.position_m
    if last is not None:
        return np.asarray(last, dtype=np.float64)
    if v.station_m is not None:
        return v.station_m
    return np.zeros(3)
