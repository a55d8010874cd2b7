"""The executor's events as MQTT ``events`` payloads (JSON-ready dicts, units in names).

Planner events keep the planner's kind (``search``, ``node_occupied``, ``uav_lost``, ...);
its phase changes become ``state`` events (``from`` / ``to`` the paper's states:
unassigned, assigned, explore, occupied, lost). Each carries the vehicle's MAVLink
``sysid`` and the planner's ``uav_id``. ``time_s`` is mission time: simulated seconds
since the deployment started (the planner's clock). The executor's own events
(``vehicle_lost``, ``command``, ``paused``, ...) are built with :func:`live_event`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ground_station.mqtt import event_payload
from planner import Event, EventKind

_DROPPED = frozenset({"convergence"})  # per-iteration costs: report.json has them


def planner_event(event: Event, sysid_of: Mapping[int, int]) -> dict[str, Any]:
    """A planner Event -> an events payload."""
    uav = event.uav_id
    sysid = sysid_of.get(uav) if uav is not None else None
    data = {k: _plain(v) for k, v in event.data.items() if k not in _DROPPED}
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
    return event_payload(
        kind, time_s=round(time_s, 3), sysid=sysid, **{k: _plain(v) for k, v in details.items()}
    )


def _plain(value: Any) -> Any:
    """JSON types only: numpy to Python, non-finite floats to None, tuples to lists;
    floats to 0.1 mm, except degrees (keys ending ``_deg``), which keep every digit."""
    if isinstance(value, Mapping):
        return {
            str(k): (v if str(k).endswith("_deg") and isinstance(v, float) else _plain(v))
            for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        return round(x, 4) if math.isfinite(x) else None  # metres, seconds: 0.1 mm, 0.1 ms
    if hasattr(value, "value"):  # enums
        return value.value
    return value
