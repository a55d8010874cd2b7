"""Mission upload: MISSION_COUNT -> MISSION_REQUEST_INT* -> MISSION_ITEM_INT* -> MISSION_ACK.

The vehicle drives the exchange; we answer every request (a repeated request gets the same
item again, so a lost item costs one re-request, not the upload). When nothing comes
within ``mission_timeout_s`` we nudge: the last item sent again, or MISSION_COUNT (a
fresh start) if nothing was requested yet or the last item went out and its ACK never
came. After ``mission_retries`` silent periods in a row the upload
fails with TIMEOUT. A MISSION_ACK ACCEPTED before the last item was requested is a stale
answer to an earlier upload and is ignored. The same code uploads fences and rally points
(``mission_type``). ArduPilot keeps home at seq 0 of the mission, so its strategy has
us send a home placeholder first, as Mission Planner and QGroundControl do.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from ground_station.links import messages
from ground_station.links.codec import enum_name, mavlink
from ground_station.links.commands import said
from ground_station.links.errors import LinkTimeoutError, MissionRejectedError
from ground_station.links.flavours import FlavourStrategy
from ground_station.links.types import AltitudeFrame, HomePosition, MissionItem, MissionType

if TYPE_CHECKING:
    from ground_station.links.transport import MavlinkConnection

MAV_MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
_REQUESTS = frozenset({"MISSION_REQUEST_INT", "MISSION_REQUEST"})


def wire_items(
    items: Sequence[MissionItem],
    mission_type: MissionType,
    strategy: FlavourStrategy,
    home: HomePosition | None,
) -> list[MissionItem]:
    """The items as sent, with the flavour's home placeholder where it wants one."""
    out = list(items)
    if mission_type is MissionType.MISSION and strategy.mission_home_placeholder and out:
        lat, lon, alt = (home.lat_deg, home.lon_deg, home.alt_amsl_m) if home else (0, 0, 0)
        out.insert(0, MissionItem(16, lat, lon, alt, AltitudeFrame.AMSL))
    return out


async def upload(
    conn: MavlinkConnection,
    sysid: int,
    compid: int,
    items: Sequence[MissionItem],
    mission_type: MissionType,
) -> None:
    cfg = conn.config
    loop = asyncio.get_running_loop()
    own = cfg.gcs_sysid
    n = len(items)
    label = f"upload_mission({mission_type.name}, {n} items)"

    def ours(m: Any) -> bool:
        if m.get_type() == "STATUSTEXT":
            return True
        return bool(m.mission_type == mission_type and m.target_system in (0, own))

    texts: list[str] = []
    requested: set[int] = set()
    last_sent: int | None = None
    silent = 0
    # A vehicle that keeps re-requesting forever must not keep us forever either.
    budget = (n + 1) * (cfg.mission_retries + 1) * 4
    with conn.channel(sysid).subscribe(_REQUESTS | {"MISSION_ACK", "STATUSTEXT"}, ours) as sub:
        conn.send(sysid, messages.mission_count(sysid, compid, n, mission_type))
        deadline = loop.time() + cfg.mission_timeout_s
        while budget > 0:
            msg = await sub.get(deadline)
            deadline = loop.time() + cfg.mission_timeout_s
            if msg is None:
                silent += 1
                if silent > cfg.mission_retries:
                    break
                if last_sent is None or last_sent == n - 1:
                    # Nothing requested yet, or silence after the last item: its ACK may be
                    # lost, so start over (an upload is idempotent, a fresh one re-ACKs).
                    requested.clear()
                    last_sent = None
                    conn.send(sysid, messages.mission_count(sysid, compid, n, mission_type))
                else:
                    item = messages.mission_item_int(
                        sysid, compid, last_sent, items[last_sent], mission_type
                    )
                    conn.send(sysid, item)
                continue
            budget -= 1
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                texts.append(str(msg.text))
                continue
            silent = 0
            if kind in _REQUESTS:
                if not 0 <= msg.seq < n:
                    continue  # a request for an item we never announced: not ours to answer
                requested.add(msg.seq)
                last_sent = msg.seq
                conn.send(
                    sysid,
                    messages.mission_item_int(sysid, compid, msg.seq, items[msg.seq], mission_type),
                )
                continue
            if msg.type == MAV_MISSION_ACCEPTED:
                if n == 0 or (n - 1) in requested:
                    return
                continue  # stale ACK of an earlier upload
            result = enum_name("MAV_MISSION_RESULT", msg.type)
            raise MissionRejectedError(
                f"{label} on vehicle {sysid}: {result}{said(texts)}",
                command=label,
                sysid=sysid,
                result=result,
            )
    where = "MISSION_COUNT" if last_sent is None else f"item {last_sent}"
    raise LinkTimeoutError(
        f"{label} on vehicle {sysid}: no answer after {where} "
        f"({cfg.mission_retries + 1} periods of {cfg.mission_timeout_s:g} s){said(texts)}",
        command=label,
        sysid=sysid,
        attempts=cfg.mission_retries + 1,
    )
