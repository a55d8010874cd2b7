"""The mission on MQTT: per-vehicle state, the relay network, events (DESIGN.md topics).

``vehicles/<sysid>/state`` is ``ground_station.mqtt``'s vehicle state from MAVLink (the
same fields a replayed tlog gives) plus the deployment's view of the vehicle:
``uav_id``, ``deployment_state`` (unassigned, assigned, explore, occupied, lost),
``chain_index``, ``lost`` and ``lost_reason``, and ``mission_time_s``. It is published
on every mode, arming or deployment-state change, and otherwise at most every 0.5 s of
mission time (and never faster than 20 Hz of wall time per vehicle, whatever the
speedup). ``network`` is the chain (base, then the relays in hop order, at their
observed positions) with link lengths, on every change of the chain and at least
every 1 s of mission time; with the mission's link model it also carries the route from
the base to every UAV (``routes``, ``hop_counts``, ``unreachable``) and each chain link's
quality, and with the network emulator's status its counters (``emulator``).

Nothing here blocks: the publisher stores the latest value per topic and queues events.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from typing import Any

import numpy as np

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.network_view import EmulatorStatus, emulator_summary
from ground_station.executor.types import StepView
from ground_station.mqtt import (
    HANDLED_TYPES,
    MqttPublisher,
    NetworkNode,
    VehicleState,
    network_payload,
    network_routes,
    state_events,
    state_payload,
    statustext_event,
    update_state,
)
from planner import GeoOrigin, LinkModel, Phase

STATE_EVERY_S = 0.5  # mission time between state messages of one vehicle
STATE_MIN_WALL_S = 0.05
NETWORK_EVERY_S = 1.0
NETWORK_MIN_WALL_S = 0.1
_PUMP_TYPES = frozenset(HANDLED_TYPES | {"STATUSTEXT"})


class MqttGlue:
    """ExecutorListener that publishes the mission; its ``pump`` tasks feed vehicle states."""

    def __init__(
        self,
        mqtt: MqttPublisher,
        *,
        comm_range_m: float,
        clock_now: Any,
        speedup: float,
        link_model: LinkModel | None = None,
        emulator: EmulatorStatus | None = None,
    ) -> None:
        self.mqtt = mqtt
        self.comm_range_m = comm_range_m
        self.link_model = link_model
        self.emulator = emulator
        self._now = clock_now  # mission clock (simulated seconds)
        self._speedup = speedup
        self.origin: GeoOrigin | None = None
        self._states: dict[int, VehicleState] = {}
        self._deploy: dict[int, dict[str, Any]] = {}
        self._last_state: dict[int, tuple[float, float]] = {}  # sysid -> (sim, wall)
        self._last_network: tuple[float, float] = (-math.inf, -math.inf)
        self._chain_key: tuple[Any, ...] = ()
        self._mission_time_s = 0.0

    # --- ExecutorListener --------------------------------------------------------------------
    def on_event(self, payload: dict[str, Any]) -> None:
        if payload.get("kind") == "fleet" and "origin" in payload:
            o = payload["origin"]  # full precision: state payloads convert with it
            self.origin = GeoOrigin(o["lat_deg"], o["lon_deg"], o["alt_m"])
        self.mqtt.publish_event(payload)

    def on_step(self, view: StepView) -> None:
        self._mission_time_s = view.time_s
        state = view.state
        for v in view.vehicles:
            if not v.uav_id:
                continue
            u = state.uav(v.uav_id)
            deploy = {
                "uav_id": v.uav_id,
                "deployment_state": u.phase.value,
                "chain_index": u.chain_index if u.phase is not Phase.UNASSIGNED else None,
                "lost": v.lost,
                "lost_reason": v.lost_reason or None,
            }
            changed = deploy != self._deploy.get(v.sysid)
            self._deploy[v.sysid] = deploy
            if changed:
                self._publish_state(v.sysid, force=True)
        self._network(view)

    # --- vehicle state -----------------------------------------------------------------------
    async def pump(self, v: FleetVehicle, conn: Any) -> None:
        """Feed vehicle ``v``'s MAVLink messages into its state until cancelled."""
        loop = asyncio.get_running_loop()
        sysid = v.sysid
        self._states.setdefault(sysid, VehicleState(sysid=sysid))
        me = asyncio.current_task()
        with conn.channel(sysid).subscribe(_PUMP_TYPES, lambda m: True) as sub:
            while True:
                msg = await sub.get(loop.time() + 3600.0)
                if me is not None and me.cancelling():
                    # Python 3.11's wait_for can swallow a cancel that races a wake-up
                    raise asyncio.CancelledError
                if msg is None:
                    continue
                now = time.time()
                if msg.get_type() == "STATUSTEXT":
                    with contextlib.suppress(ValueError):
                        self.mqtt.publish_event(
                            self._mission_timed(statustext_event(msg, time_s=now))
                        )
                    continue
                before = self._states[sysid]
                after = update_state(before, msg, time_s=now)
                if after is before:
                    continue
                self._states[sysid] = after
                news = state_events(before, after)
                for e in news:
                    self.mqtt.publish_event(self._mission_timed(e))
                self._publish_state(sysid, force=bool(news))

    def _mission_timed(self, event: dict[str, Any]) -> dict[str, Any]:
        """A MAVLink-derived event on the mission clock like every other event (``time_s``),
        with the UNIX time it was received as ``unix_time_s``."""
        return {**event, "time_s": round(self._mission_time_s, 3), "unix_time_s": event["time_s"]}

    def _publish_state(self, sysid: int, *, force: bool) -> None:
        sim, wall = self._now(), time.monotonic()
        last_sim, last_wall = self._last_state.get(sysid, (-math.inf, -math.inf))
        if wall - last_wall < STATE_MIN_WALL_S and not force:
            return
        if sim - last_sim < STATE_EVERY_S and not force:
            return
        state = self._states.get(sysid) or VehicleState(sysid=sysid)
        payload = state_payload(state, self.origin)
        payload.update(self._deploy.get(sysid, {"uav_id": None, "deployment_state": None}))
        payload["mission_time_s"] = round(self._mission_time_s, 3)
        try:
            self.mqtt.publish_state(sysid, payload)
        except ValueError:  # a NaN from a broken frame: skip this one, the next will do
            return
        self._last_state[sysid] = (sim, wall)

    # --- the network -------------------------------------------------------------------------
    def _network(self, view: StepView) -> None:
        state = view.state
        by_uav = {v.uav_id: v for v in view.vehicles}
        key = (state.node_owner, state.status)
        sim, wall = self._now(), time.monotonic()
        due = sim - self._last_network[0] >= NETWORK_EVERY_S
        if key == self._chain_key and not (
            due and wall - self._last_network[1] >= NETWORK_MIN_WALL_S
        ):
            return
        self._chain_key = key
        self._last_network = (sim, wall)
        base = state.config.base_m
        chain = [NetworkNode("base", float(base[0]), float(base[1]), float(base[2]), state="base")]
        for owner, node in zip(state.node_owner, state.nodes_m, strict=True):
            v = by_uav.get(owner) if owner is not None else None
            p = _seen(v, node)
            chain.append(
                NetworkNode(
                    f"uav{owner}" if owner is not None else "lost",
                    p[0], p[1], p[2],
                    sysid=v.sysid if v is not None else None,
                    state=state.uav(owner).phase.value if owner is not None else "lost",
                )
            )  # fmt: skip
        others = []
        for u in state.uavs:
            if u.flying:
                v = by_uav.get(u.uav_id)
                p = _seen(v, u.position_m)
                others.append(
                    NetworkNode(f"uav{u.uav_id}", p[0], p[1], p[2],
                                sysid=v.sysid if v else None, state=u.phase.value)
                )  # fmt: skip
        target = state.config.target_m
        routes = quality = None
        if self.link_model is not None:  # the radio's view: routes over whoever is up there
            held = [n for n in chain if n.id != "lost"]
            routes, quality = network_routes([*held, *others], self.link_model)
        emulator = None
        if self.emulator is not None:
            uav_of = {v.sysid: v.uav_id for v in view.vehicles}
            emulator = emulator_summary(self.emulator.latest, uav_of)
        payload = network_payload(
            chain, comm_range_m=self.comm_range_m, time_s=round(view.time_s, 3), others=others,
            routes=routes, link_quality=quality, emulator=emulator,
        )  # fmt: skip
        payload["target_m"] = [float(target[0]), float(target[1]), float(target[2])]
        payload["complete"] = state.status.value == "complete"
        with contextlib.suppress(ValueError):
            self.mqtt.publish_network(payload)


def _seen(v: FleetVehicle | None, fallback: Any) -> tuple[float, float, float]:
    p = v.position_m if v is not None else None
    q = np.asarray(fallback if p is None else p, dtype=np.float64)
    return float(q[0]), float(q[1]), float(q[2])
