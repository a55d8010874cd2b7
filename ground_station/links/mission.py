"""Mission upload: MISSION_COUNT -> MISSION_REQUEST_INT* -> MISSION_ITEM_INT* -> MISSION_ACK.

The vehicle drives the exchange; we answer every request (a repeated request gets the same
item again, so a lost item costs one re-request, not the upload). When nothing comes
within ``mission_timeout_s`` we nudge: MISSION_COUNT again if nothing was requested yet,
else the last item sent (the vehicle may be waiting for it), and if the last item has
gone out twice without an ACK, the ACK was lost: a fresh MISSION_COUNT starts over (an
upload is idempotent). After ``mission_retries`` silent periods in a row the upload
fails with TIMEOUT. A MISSION_ACK ACCEPTED before the last item was requested is a stale
answer to an earlier upload and is ignored; an ERROR / OPERATION_CANCELLED that follows
one of our resends may be the vehicle's answer to the resend itself, and restarts the
upload (bounded) rather than failing it; so does an OPERATION_CANCELLED at any time (the
vehicle's own upload timeout ran out after lost items: ArduPilot answers so). The same code
uploads fences and rally points (``mission_type``). ArduPilot keeps home at seq 0 of the
mission, so its strategy has us send a home placeholder first, as Mission Planner and
QGroundControl do.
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
    from ground_station.links.protocol import LinkWire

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


# Answers a resend of ours may provoke from a vehicle that had moved on (PX4 cancels a
# transfer on a second MISSION_COUNT; a stray item after the end is an ERROR): after a
# nudge these restart the upload instead of failing it. Every other refusal is final.
_PROVOKABLE = frozenset(
    {
        mavlink.MAV_MISSION_ERROR,
        mavlink.MAV_MISSION_INVALID_SEQUENCE,
        mavlink.MAV_MISSION_OPERATION_CANCELLED,
    }
)


async def upload(
    conn: LinkWire,
    sysid: int,
    compid: int,
    items: Sequence[MissionItem],
    mission_type: MissionType,
) -> None:
    own = conn.config.gcs_sysid

    def ours(m: Any) -> bool:
        if m.get_type() == "STATUSTEXT":
            return True
        return bool(m.mission_type == mission_type and m.target_system in (0, own))

    with conn.channel(sysid).subscribe(_REQUESTS | {"MISSION_ACK", "STATUSTEXT"}, ours) as sub:
        await _Upload(
            conn, sysid=sysid, compid=compid, items=items, mission_type=mission_type, sub=sub
        ).run()


class _Upload:
    """One upload's bookkeeping: what was requested, what to resend when nothing comes."""

    def __init__(
        self,
        conn: LinkWire,
        *,
        sysid: int,
        compid: int,
        items: Sequence[MissionItem],
        mission_type: MissionType,
        sub: Any,
    ) -> None:
        self.conn, self.sysid, self.compid = conn, sysid, compid
        self.items, self.mission_type, self.sub = items, mission_type, sub
        self.n = len(items)
        self.label = f"upload_mission({mission_type.name}, {self.n} items)"
        self.texts: list[str] = []
        self.requested: set[int] = set()
        self.last_sent: int | None = None
        self.tail_resent = False  # the last item went out again once since the last request
        self.nudged = False  # we resent something: a vehicle's error may be our doing
        self.restarts = 0

    def _count(self) -> None:
        self.requested.clear()
        self.last_sent = None
        self.tail_resent = False
        self.conn.send(
            self.sysid, messages.mission_count(self.sysid, self.compid, self.n, self.mission_type)
        )

    def _item(self, seq: int) -> None:
        msg = messages.mission_item_int(
            self.sysid, self.compid, seq, self.items[seq], self.mission_type
        )
        self.conn.send(self.sysid, msg)

    def _nudge(self) -> None:
        """Nothing came for a period: resend what the vehicle most likely missed."""
        self.nudged = True
        if self.last_sent is None:
            self._count()  # the count, or the vehicle's first request, went missing
        elif self.last_sent < self.n - 1 or not self.tail_resent:
            self.tail_resent = self.last_sent == self.n - 1
            self._item(self.last_sent)  # the vehicle may still be waiting for it
        else:
            self._count()  # all sent, still no ACK: it was lost; start over (idempotent)

    async def run(self) -> None:
        cfg = self.conn.config
        loop = asyncio.get_running_loop()
        silent = 0
        # A vehicle that keeps re-requesting forever must not keep us forever either.
        budget = (self.n + 1) * (cfg.mission_retries + 1) * 4
        self._count()
        while budget > 0:
            msg = await self.sub.get(loop.time() + cfg.mission_timeout_s)
            if msg is None:
                silent += 1
                if silent > cfg.mission_retries:
                    break
                self._nudge()
                continue
            budget -= 1
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                self.texts.append(str(msg.text))
                continue
            silent = 0
            if kind in _REQUESTS:
                if 0 <= msg.seq < self.n:  # else not an item we announced: not ours
                    self.requested.add(msg.seq)
                    self.last_sent = msg.seq
                    self.tail_resent = False
                    self._item(msg.seq)
                continue
            if msg.type == MAV_MISSION_ACCEPTED:
                if self.n == 0 or (self.n - 1) in self.requested:
                    return
                continue  # stale ACK of an earlier upload
            # OPERATION_CANCELLED unprovoked: the vehicle gave up waiting for an item (its own
            # timeout, after our answers to its requests were lost): start over, bounded.
            gave_up = msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
            if (
                msg.type in _PROVOKABLE
                and (self.nudged or gave_up)
                and self.restarts < cfg.mission_retries
            ):
                self.restarts += 1
                self._count()
                continue
            result = enum_name("MAV_MISSION_RESULT", msg.type)
            raise MissionRejectedError(
                f"{self.label} on vehicle {self.sysid}: {result}{said(self.texts)}",
                command=self.label,
                sysid=self.sysid,
                result=result,
            )
        where = "MISSION_COUNT" if self.last_sent is None else f"item {self.last_sent}"
        raise LinkTimeoutError(
            f"{self.label} on vehicle {self.sysid}: no answer after {where} "
            f"({cfg.mission_retries + 1} periods of {cfg.mission_timeout_s:g} s)"
            f"{said(self.texts)}",
            command=self.label,
            sysid=self.sysid,
            attempts=cfg.mission_retries + 1,
        )
