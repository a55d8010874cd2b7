"""The executor's events as MQTT ``events`` payloads (JSON-ready dicts, units in names).

Planner events keep the planner's kind (``search``, ``node_occupied``, ``uav_lost``, ...);
its phase changes become ``state`` events (``from`` / ``to`` the paper's states:
unassigned, assigned, explore, occupied, lost). Each carries the vehicle's MAVLink
``sysid`` and the planner's ``uav_id``. ``time_s`` is mission time: simulated seconds
since the deployment started (the planner's clock). The executor's own events
(``vehicle_lost``, ``command``, ``paused``, ...) are built with :func:`live_event`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ground_station.mqtt import event_payload
from planner import Event, EventKind, json_ready

_DROPPED = frozenset({"convergence"})  # per-iteration costs: report.json has them


def planner_event(event: Event, sysid_of: Mapping[int, int]) -> dict[str, Any]:
    """A planner Event -> an events payload."""
    uav = event.uav_id
    sysid = sysid_of.get(uav) if uav is not None else None
    data = json_ready({k: v for k, v in event.data.items() if k not in _DROPPED})
    if event.kind is EventKind.PHASE:
        transition = {"from": data.pop("from", None), "to": data.pop("to", None)}
        return event_payload(
            "state", time_s=round(event.time_s, 3), sysid=sysid, uav_id=uav, **transition, **data
        )
    return event_payload(
        event.kind.value, time_s=round(event.time_s, 3), sysid=sysid, uav_id=uav, **data
    )


def live_event(kind: str, time_s: float, **details: Any) -> dict[str, Any]:
    """An event of the executor itself (not the planner's)."""
    sysid = details.pop("sysid", None)
    return event_payload(kind, time_s=round(time_s, 3), sysid=sysid, **json_ready(details))
