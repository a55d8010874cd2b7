"""The MAVLink mission protocol (upload, download, clear) for one vehicle, sans-I/O.

Mission types 0 (mission), 1 (fence) and 2 (rally) are stored; type 0 goes to the
autopilot, which flies it in AUTO / AUTO.MISSION. Fence and rally items are stored and
returned but not enforced (the cylinder fence parameters are). ArduPilot's quirk is
kept: item 0 of a mission is home, a download always has it and AUTO starts at 1.
Uploads are driven by the vehicle, which re-requests a missing item after 0.5 s of
wall-clock time (the partner's timeouts are wall-clock too) and gives up after 5 tries.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vehicle_sim.codec import Encoder, message_def
from vehicle_sim.intents import MissionItem

MISSION_COUNT = message_def("MISSION_COUNT")
MISSION_REQUEST_INT = message_def("MISSION_REQUEST_INT")
MISSION_ITEM_INT = message_def("MISSION_ITEM_INT")
MISSION_ITEM = message_def("MISSION_ITEM")
MISSION_ACK = message_def("MISSION_ACK")
MISSION_ITEM_REACHED = message_def("MISSION_ITEM_REACHED")

ACCEPTED, ERROR, UNSUPPORTED, NO_SPACE, INVALID_SEQUENCE, CANCELLED = 0, 1, 3, 4, 13, 15
MAX_ITEMS = 1000
RETRY_S = 0.5
RETRIES = 5
_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})


@dataclass(slots=True)
class _Upload:
    mission_type: int
    count: int
    partner: tuple[int, int]
    items: list[MissionItem]
    asked_wall_s: float
    tries: int = 1


class MissionProtocol:
    """Handles MISSION_* messages; ``out`` collects the frames to send."""

    def __init__(
        self,
        enc: Encoder,
        *,
        types: frozenset[int],
        home_item: Callable[[], MissionItem] | None,
        on_mission: Callable[[tuple[MissionItem, ...]], None],
    ) -> None:
        self.enc = enc
        self.types = types
        self.home_item = home_item  # ArduPilot: item 0 is home
        self.on_mission = on_mission
        self.stored: dict[int, tuple[MissionItem, ...]] = dict.fromkeys(types, ())
        self.upload: _Upload | None = None
        self.out: list[bytes] = []

    def _ack(self, partner: tuple[int, int], result: int, mission_type: int) -> None:
        self.out.append(self.enc.pack(MISSION_ACK, partner[0], partner[1], result, mission_type))

    def _request(self, up: _Upload) -> None:
        seq = len(up.items)
        self.out.append(
            self.enc.pack(MISSION_REQUEST_INT, seq, up.partner[0], up.partner[1], up.mission_type)
        )

    def count(self, partner: tuple[int, int], count: int, mission_type: int, wall_s: float) -> None:
        if mission_type not in self.types:
            self._ack(partner, UNSUPPORTED, mission_type)
            return
        if count > MAX_ITEMS:
            self._ack(partner, NO_SPACE, mission_type)
            return
        if count == 0:
            self._store(mission_type, ())
            self._ack(partner, ACCEPTED, mission_type)
            return
        self.upload = _Upload(mission_type, count, partner, [], wall_s)
        self._request(self.upload)

    def item(self, partner: tuple[int, int], item: MissionItem, wall_s: float) -> None:
        up = self.upload
        if up is None or up.mission_type != item.mission_type or up.partner != partner:
            return  # not part of an upload we run: the partner times out and restarts
        expected = len(up.items)
        if item.seq != expected:
            self._request(up)  # a duplicate or a skip: ask again for the one we need
            return
        up.items.append(item)
        up.asked_wall_s, up.tries = wall_s, 1
        if len(up.items) < up.count:
            self._request(up)
            return
        self.upload = None
        self._store(up.mission_type, tuple(up.items))
        self._ack(partner, ACCEPTED, up.mission_type)

    def _store(self, mission_type: int, items: tuple[MissionItem, ...]) -> None:
        self.stored[mission_type] = items
        if mission_type == 0:
            self.on_mission(items)

    def request_list(self, partner: tuple[int, int], mission_type: int) -> None:
        if mission_type not in self.types:
            self._ack(partner, UNSUPPORTED, mission_type)
            return
        count = len(self._items(mission_type))
        self.out.append(self.enc.pack(MISSION_COUNT, count, partner[0], partner[1], mission_type))

    def _items(self, mission_type: int) -> tuple[MissionItem, ...]:
        items = self.stored.get(mission_type, ())
        if mission_type == 0 and self.home_item is not None:
            return (self.home_item(), *items[1:])
        return items

    def request(
        self, partner: tuple[int, int], seq: int, mission_type: int, *, as_int: bool
    ) -> None:
        if mission_type not in self.types:
            self._ack(partner, UNSUPPORTED, mission_type)
            return
        items = self._items(mission_type)
        if not 0 <= seq < len(items):
            self._ack(partner, INVALID_SEQUENCE, mission_type)
            return
        it = items[seq]
        # MISSION_ITEM_INT carries x, y as integers (1e-7 degrees, or 1e-4 m in a local
        # frame); the old MISSION_ITEM as floats in degrees / metres
        scale = 1e-7 if it.frame in _GLOBAL_FRAMES else 1e-4
        x, y = (it.x, it.y) if as_int else (it.x * scale, it.y * scale)
        self.out.append(
            self.enc.pack(
                MISSION_ITEM_INT if as_int else MISSION_ITEM,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                x,
                y,
                it.z,
                seq,
                it.command,
                partner[0],
                partner[1],
                it.frame,
                it.current,
                it.autocontinue,
                mission_type,
            )
        )

    def clear(self, partner: tuple[int, int], mission_type: int) -> None:
        kinds = self.types if mission_type == 255 else {mission_type}
        if not kinds <= self.types:
            self._ack(partner, UNSUPPORTED, mission_type)
            return
        for kind in kinds:
            self._store(kind, ())
        self._ack(partner, ACCEPTED, mission_type)

    def reached(self, seq: int) -> None:
        self.out.append(self.enc.pack(MISSION_ITEM_REACHED, seq))

    def tick(self, wall_s: float) -> None:
        up = self.upload
        if up is None or wall_s - up.asked_wall_s < RETRY_S:
            return
        if up.tries >= RETRIES:
            self.upload = None
            self._ack(up.partner, CANCELLED, up.mission_type)
            return
        up.tries += 1
        up.asked_wall_s = wall_s
        self._request(up)


def item_from_float(msg: Any) -> MissionItem:
    """A legacy MISSION_ITEM (degrees as floats) as the MISSION_ITEM_INT it stands for."""
    scale = 1e7 if msg.frame in _GLOBAL_FRAMES else 1e4
    xi = round(msg.x * scale) if math.isfinite(msg.x) else 0
    yi = round(msg.y * scale) if math.isfinite(msg.y) else 0
    xi = max(-(2**31), min(2**31 - 1, xi))
    yi = max(-(2**31), min(2**31 - 1, yi))
    return MissionItem(
        msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
        msg.param2, msg.param3, msg.param4, xi, yi, msg.z, msg.mission_type,
    )  # fmt: skip
