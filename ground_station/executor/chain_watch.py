"""Broken chains: which silent vehicles are lost, which are only cut off, and their return.

Through a multihop radio a UAV is heard only while a route of usable links joins it to
the base station. When a relay fails, every UAV beyond it falls silent at the same time:
they are *cut off*, not lost, and giving them up would use the fleet up (the mission the
network emulator first flew lost the demo that way). So a vehicle silent for the
heartbeat timeout is judged on the mission's link model (``planner.LinkModel``) over the
positions the vehicles last reported:

* if its last position can be reached from the base through the vehicles still heard,
  nothing explains its silence but itself: it is **lost** (the planner replaces it);
* otherwise it is **cut off**: the planner keeps its state with its clocks stopped
  (``Observation(contact=False)``) and the executor waits, for at most
  ``ExecutorParams.cut_off_timeout_s``, for it to be heard again.

Meanwhile the cut-off UAV's own failsafes act on the lost ground-station link (PX4:
offboard loss -> Hold after ``COM_OF_LOSS_T``, then ``NAV_DLL_ACT`` Return after
``COM_DL_LOSS_T`` + ``COM_FAIL_ACT_T``; ArduCopter: ``FS_GCS_ENABLE`` RTL after
``FS_GCS_TIMEOUT``). It is **regained** when heard again -- the chain repaired in front
of it, or its return-to-launch brought it back into reach -- and then taken back under
control (commands.py): asked back into the setpoint mode from a hold, RTL or LAND;
re-armed and taken off again, up to its hover station over its home, if it has landed.
Once it is back in the setpoint mode the planner hears it again: a relay away from its
node flies back to it (planner.repair). A vehicle that does not come back under control
within ``ExecutorParams.regain_grace_s`` is lost.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ground_station.executor.commands import Emit, FleetCommands
from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.observe import Loss
from ground_station.executor.types import ExecutorParams
from planner import LinkModel, Observation, topology
from skyrelay.clock import Clock


@dataclass(frozen=True, slots=True)
class Verdict:
    """The silent vehicles of one step: the lost ones (with why) and the cut-off ones."""

    lost: tuple[Loss, ...]
    cut_off: tuple[FleetVehicle, ...]


def judge_silent(
    silent: Sequence[Loss],
    vehicles: Sequence[FleetVehicle],
    model: LinkModel,
    base_m: np.ndarray,
) -> Verdict:
    """Lost or cut off, each silent vehicle, by whether the vehicles still heard reach it."""
    quiet = {loss.vehicle.sysid for loss in silent}
    heard = [
        v.position_m
        for v in vehicles
        if v.sysid not in quiet
        and not v.lost
        and v.airborne
        and v.position_m is not None
        and not cut_off(v)
        and not v.regain.active
    ]
    lost: list[Loss] = []
    cut: list[FleetVehicle] = []
    for loss in silent:
        last = loss.vehicle.position_m
        if last is None or _reachable(model, base_m, heard, last):
            lost.append(loss)
        else:
            cut.append(loss.vehicle)
    return Verdict(tuple(lost), tuple(cut))


def _reachable(
    model: LinkModel, base_m: np.ndarray, relays: Sequence[np.ndarray], point: np.ndarray
) -> bool:
    nodes = np.array([base_m, *relays, point], dtype=np.float64)
    return (len(nodes) - 1) in topology(model, nodes).routes()


def cut_off(v: FleetVehicle) -> bool:
    return v.regain.cut_off_s is not None


def heard_again(v: FleetVehicle, *, fresh_s: float) -> bool:
    """A cut-off vehicle's HEARTBEAT and a new position both came within ``fresh_s``."""
    snap = v.latest()
    age = snap.heartbeat_age_s
    if age is None or age > fresh_s or snap.position is None:
        return False
    return snap.time_boot_ms is not None and snap.time_boot_ms != v.last_boot_ms


class ChainWatch:
    """The executor's side of broken chains: each step, the silent vehicles judged (lost or
    cut off), the cut-off ones watched for their return, the regained ones taken back."""

    def __init__(
        self,
        vehicles: Sequence[FleetVehicle],
        fleet: FleetCommands,
        *,
        model: LinkModel,
        base_m: np.ndarray,
        params: ExecutorParams,
        clock: Clock,
        emit: Emit,
    ) -> None:
        self.vehicles = vehicles
        self.fleet = fleet
        self.model = model
        self.base_m = np.asarray(base_m, dtype=np.float64)
        self.params = params
        self.clock = clock
        self._emit = emit

    def losses(self, losses: Sequence[Loss], observations: list[Observation]) -> None:
        """Every loss of this step acted on; ``observations`` completed for the planner."""
        silent = [loss for loss in losses if loss.silent]
        verdict = judge_silent(silent, self.vehicles, self.model, self.base_m)
        for loss in [*(loss for loss in losses if not loss.silent), *verdict.lost]:
            self.fleet.lose(loss.vehicle, loss.reason)
            if loss.silent:
                observations.append(_unavailable(loss.vehicle))
        now = self.clock.now()
        for v in verdict.cut_off:
            v.regain.cut_off_s = now
            last = v.position_m
            self._emit("vehicle_cut_off", sysid=v.sysid, uav_id=v.uav_id,
                       reason="silent, and no route of usable links reaches where it was "
                       "from the base through the vehicles still heard",
                       last_position_m=last)  # fmt: skip
            self.log_cut(v)
            observations.append(_out_of_contact(v))

    def log_cut(self, v: FleetVehicle) -> None:
        self.fleet.log.warning("%s cut off beyond a broken chain (not lost)", v.label)

    def watch(self, observations: list[Observation]) -> None:
        """Cut-off vehicles heard again are taken back; those silent too long, or that do
        not come back under control, are lost."""
        p = self.params
        now = self.clock.now()
        fresh = min(1.0, p.heartbeat_timeout_s / 2)
        for v in self.vehicles:
            if v.lost:
                continue
            since = v.regain.cut_off_s
            if since is not None:
                if heard_again(v, fresh_s=fresh):
                    v.regain.cut_off_s = None
                    v.regain.since_s = now
                    snap = v.latest()
                    self._emit("vehicle_regained", sysid=v.sysid, uav_id=v.uav_id,
                               mode=snap.mode, armed=snap.armed, cut_off_s=now - since)  # fmt: skip
                    self.fleet.regain(v, base_z_m=float(self.base_m[2]),
                                      timeout_s=p.regain_grace_s)  # fmt: skip
                elif now - since > p.cut_off_timeout_s:
                    why = f"cut off for {now - since:.0f} s and not heard again"
                    self._give_up(v, why, observations)
                continue
            failed, v.regain.failed = v.regain.failed, None
            if failed is not None:
                self._give_up(v, failed, observations)

    def _give_up(self, v: FleetVehicle, reason: str, observations: list[Observation]) -> None:
        v.regain.cut_off_s = None
        v.regain.active = False
        self.fleet.lose(v, reason)
        observations[:] = [o for o in observations if o.uav_id != v.uav_id]
        observations.append(_unavailable(v))


def _unavailable(v: FleetVehicle) -> Observation:
    armed = v.latest().armed
    return Observation(v.uav_id, _last(v), np.zeros(3), available=False, flying=armed is not False)


def _out_of_contact(v: FleetVehicle) -> Observation:
    return Observation(v.uav_id, _last(v), np.zeros(3), contact=False)


def _last(v: FleetVehicle) -> np.ndarray:
    last = v.position_m
    if last is not None:
        return np.asarray(last, dtype=np.float64)
    return v.station_m if v.station_m is not None else np.zeros(3)
