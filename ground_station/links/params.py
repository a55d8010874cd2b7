"""Parameter protocol: PARAM_REQUEST_READ / PARAM_SET, each confirmed by a PARAM_VALUE echo.

Values travel in a float field. How an integer parameter sits in it depends on the
autopilot: PX4 copies the integer's bytes into the float ("bytewise"), ArduPilot converts
it (``(float)value``, "C cast"); AUTOPILOT_VERSION's capability bits say which when the
vehicle sent them, else the flavour decides. The float's bytes are read and written raw
(``codec.raw_payload`` / ``encode(raw=...)``): a bytewise integer whose pattern is a
signalling NaN would otherwise be altered on its way through a Python float.

A PARAM_SET is resent until its PARAM_VALUE echo carries the value sent. An echo with
another value (a stale echo, or the vehicle refusing or clamping) does not end the wait;
if no attempt sees the value, the last value seen is reported as REJECTED.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from ground_station.links import messages
from ground_station.links.codec import mavlink, raw_payload
from ground_station.links.commands import said
from ground_station.links.errors import LinkTimeoutError, ParamRejectedError
from ground_station.links.flavours import MAV_PARAM_TYPE_REAL32, FlavourStrategy

if TYPE_CHECKING:
    from ground_station.links.protocol import LinkWire

CAP_BYTEWISE = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
CAP_C_CAST = mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST


def param_strategy(strategy: FlavourStrategy, capabilities: int | None) -> FlavourStrategy:
    """The flavour's encoding, unless AUTOPILOT_VERSION declared one explicitly."""
    if capabilities is None:
        return strategy
    if capabilities & CAP_BYTEWISE:
        return replace(strategy, bytewise_params=True)
    if capabilities & CAP_C_CAST:
        return replace(strategy, bytewise_params=False)
    return strategy


def _same(a: float | int, b: float | int, param_type: int) -> bool:
    if param_type == MAV_PARAM_TYPE_REAL32:
        return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-9)
    return a == b


class ParamClient:
    """Parameter access to one vehicle; remembers each parameter's MAV_PARAM_TYPE."""

    def __init__(self, conn: LinkWire, sysid: int) -> None:
        self._conn = conn
        self._sysid = sysid
        self.types: dict[str, int] = {}
        self._lock = asyncio.Lock()

    def _matcher(self, name: str) -> Any:
        def match(m: Any) -> bool:
            return bool(m.get_type() == "STATUSTEXT" or m.param_id == name)

        return match

    async def get(self, name: str, compid: int, strategy: FlavourStrategy) -> float | int:
        cfg = self._conn.config
        messages.param_id(name)  # validates before anything is sent
        loop = asyncio.get_running_loop()
        channel = self._conn.channel(self._sysid)
        label = f"param_get({name})"
        texts: list[str] = []
        async with self._lock:
            with channel.subscribe({"PARAM_VALUE", "STATUSTEXT"}, self._matcher(name)) as sub:
                for _attempt in range(cfg.param_retries + 1):
                    self._conn.send(
                        self._sysid, messages.param_request_read(self._sysid, compid, name)
                    )
                    deadline = loop.time() + cfg.param_timeout_s
                    while (msg := await sub.get(deadline)) is not None:
                        if msg.get_type() == "STATUSTEXT":
                            texts.append(str(msg.text))
                            continue
                        self.types[name] = msg.param_type
                        return strategy.decode_param(raw_payload(msg)[:4], msg.param_type)
        raise LinkTimeoutError(
            f"{label} on vehicle {self._sysid}: no PARAM_VALUE after {cfg.param_retries + 1} "
            f"attempts (unknown parameter, or the vehicle stopped answering){said(texts)}",
            command=label,
            sysid=self._sysid,
            attempts=cfg.param_retries + 1,
        )

    async def set(
        self, name: str, value: float, compid: int, strategy: FlavourStrategy
    ) -> float | int:
        cfg = self._conn.config
        if name not in self.types:
            await self.get(name, compid, strategy)
        param_type = self.types[name]
        try:
            raw = strategy.encode_param(value, param_type)
        except ValueError as exc:
            raise ValueError(f"param_set({name}, {value!r}): {exc}") from None
        wanted = strategy.decode_param(raw, param_type)
        loop = asyncio.get_running_loop()
        channel = self._conn.channel(self._sysid)
        label = f"param_set({name}={wanted!r})"
        texts: list[str] = []
        seen: float | int | None = None
        msg_out = messages.param_set(self._sysid, compid, name, raw, param_type)
        async with self._lock:
            with channel.subscribe({"PARAM_VALUE", "STATUSTEXT"}, self._matcher(name)) as sub:
                for _attempt in range(cfg.param_retries + 1):
                    self._conn.send(
                        self._sysid, msg_out, raw=(messages.PARAM_SET_VALUE_OFFSET, raw)
                    )
                    deadline = loop.time() + cfg.param_timeout_s
                    while (msg := await sub.get(deadline)) is not None:
                        if msg.get_type() == "STATUSTEXT":
                            texts.append(str(msg.text))
                            continue
                        seen = strategy.decode_param(raw_payload(msg)[:4], msg.param_type)
                        if _same(seen, wanted, param_type):
                            return seen
        if seen is not None:
            raise ParamRejectedError(
                f"{label} on vehicle {self._sysid}: the vehicle kept {name}={seen!r}{said(texts)}",
                command=label,
                sysid=self._sysid,
                result="REJECTED",
            )
        raise LinkTimeoutError(
            f"{label} on vehicle {self._sysid}: no PARAM_VALUE echo after "
            f"{cfg.param_retries + 1} attempts{said(texts)}",
            command=label,
            sysid=self._sysid,
            attempts=cfg.param_retries + 1,
        )
