"""MavsdkRequests: the request side of the MAVSDK link (bounded, retried, mapped to LinkError).

Each MAVSDK request is started through a plugin's callback variant and awaited with a
timeout (``MavsdkBridge.call``); the parameter calls, which MAVSDK offers only blocking,
run on a daemon thread each (``MavsdkBridge.call_blocking``). A TIMEOUT (or BUSY) is
retried after a look at the vehicle's state -- the first attempt may have worked and
only its answer been lost -- and any other result raises at once: ``CommandRejectedError``
/ ``MissionRejectedError`` / ``ParamRejectedError`` naming the command, the system id and
the result (MAVSDK's result name, or for COMMAND_LONG sent through ``MavlinkDirect`` the
vehicle's own MAV_RESULT), with the vehicle's STATUSTEXT reasons when it gave some.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import Counter
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from mavsdk.plugins.action import Action
from mavsdk.plugins.mavlink_direct import (
    MavlinkDirect,
    MavlinkDirectResult,
    MavlinkMessage,
)
from mavsdk.plugins.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw import MissionRaw
from mavsdk.plugins.offboard import Offboard
from mavsdk.plugins.param import Param, ParamError, ParamResult

from ground_station.links import messages, mission
from ground_station.links.codec import enum_name
from ground_station.links.commands import REASON_GRACE_S, said
from ground_station.links.errors import (
    CommandRejectedError,
    LinkError,
    LinkTimeoutError,
    MissionRejectedError,
    ParamRejectedError,
)
from ground_station.links.link_base import Done, LinkBase
from ground_station.links.types import MissionItem, MissionType

if TYPE_CHECKING:
    from ground_station.links.mavsdk_connection import MavsdkConnection

Rejection = type[LinkError]
# MAVSDK result names that mean "no answer": retried like a lost COMMAND_ACK.
_NO_ANSWER = frozenset({"TIMEOUT", "BUSY"})
# MAVSDK spells some results its own way; ours are the MAVLink names.
_RESULT_NAMES = {"COMMAND_DENIED": "DENIED"}
_UPLOADS = {
    MissionType.MISSION: "upload_mission_async",
    MissionType.FENCE: "upload_geofence_async",
    MissionType.RALLY: "upload_rally_points_async",
}
DISCOVERY_TIMEOUT_S = 5.0  # for MAVSDK to register a system our socket has already heard


@dataclass(slots=True)
class Plugins:
    system: Any
    action: Any
    offboard: Any
    param: Any
    mission: Any
    direct: Any


class MavsdkRequests(LinkBase):
    """Requests to one vehicle through MAVSDK; ``MavsdkLink`` adds commands and setpoints."""

    def __init__(self, conn: MavsdkConnection, sysid: int) -> None:
        super().__init__(conn.transport, sysid)
        self._conn = conn
        self._bridge = conn.bridge
        # MAVSDK's own attempts (1 + 3 retries at its timeout) fit well inside this.
        self._call_timeout_s = 5 * conn.config.command_timeout_s + 1.0
        self._plugins: Plugins | None = None
        self._param_is_int: dict[str, bool] = {}

    async def _p(self, command: str) -> Plugins:
        self._require_vehicle(command)
        if self._plugins is None:
            system = await self._bridge.system(self._sysid, DISCOVERY_TIMEOUT_S)
            if self._plugins is None:
                self._plugins = Plugins(
                    system, Action(system), Offboard(system), Param(system),
                    MissionRaw(system), MavlinkDirect(system),
                )  # fmt: skip
        return self._plugins

    async def _attempts(
        self,
        name: str,
        once: Callable[[], Awaitable[str]],
        *,
        retries: int,
        done: Done | None = None,
        rejection: Rejection = CommandRejectedError,
    ) -> None:
        """``once`` returns MAVSDK's result name; SUCCESS returns, TIMEOUT/BUSY retry.

        A refusal of a repeated command -- ours, or one MAVSDK sent again by itself when an
        ACK was lost -- may answer a copy that came after one that worked (ArduCopter
        refuses a second NAV_TAKEOFF: "already flying"): it counts as success once the
        effect shows, within the confirmation time.
        """
        loop = asyncio.get_running_loop()
        texts: list[str] = []
        attempts, last = 0, "TIMEOUT"
        with self._channel.subscribe({"STATUSTEXT"}, lambda m: True) as sub:
            for attempt in range(retries + 1):
                if attempt > 0 and done is not None and done(self.latest()):
                    return  # the earlier attempt worked; only its answer went missing
                attempts += 1
                sent_before = self._bridge.commands_to(self._sysid)
                try:
                    last = await once()
                except LinkTimeoutError:
                    last = "TIMEOUT"
                if last == "SUCCESS":
                    return
                if last in _NO_ANSWER:
                    continue
                repeated = attempt > 0 or _repeated(
                    sent_before, self._bridge.commands_to(self._sysid)
                )
                if repeated and done is not None and await self._shows(done, name):
                    return
                grace = loop.time() + REASON_GRACE_S  # the reason may trail the refusal
                while (msg := await sub.get(grace)) is not None:
                    texts.append(_text(msg))
                result = _RESULT_NAMES.get(last, last)
                raise rejection(
                    f"{name} on vehicle {self._sysid}: {result}{said(texts)}",
                    command=name,
                    sysid=self._sysid,
                    result=result,
                )
            while (msg := await sub.get(loop.time())) is not None:
                texts.append(_text(msg))
        if done is not None and done(self.latest()):
            return
        raise LinkTimeoutError(
            f"{name} on vehicle {self._sysid}: no answer through MAVSDK after {attempts} "
            f"attempts ({last}){said(texts)}",
            command=name,
            sysid=self._sysid,
            attempts=attempts,
        )

    async def _shows(self, done: Done, name: str) -> bool:
        try:
            await self.wait_until(done, timeout_s=self._conn.config.confirm_timeout_s, what=name)
        except LinkTimeoutError:
            return False
        return True

    async def _action(
        self, name: str, start: Callable[[Any, Callable[..., None]], None],
        *, done: Done | None = None,
    ) -> None:  # fmt: skip
        """One Action/Offboard request (``start(plugins, callback)``), with retries."""
        p = await self._p(name)

        async def once() -> str:
            (result,) = await self._bridge.call(
                lambda cb: start(p, cb), timeout_s=self._call_timeout_s, what=name,
                sysid=self._sysid,
            )  # fmt: skip
            return str(result.name)

        async with self._command_lock:
            await self._attempts(name, once, retries=self._conn.config.command_retries, done=done)

    async def _command_long(
        self, name: str, command: int, params: Sequence[float], *, done: Done | None = None
    ) -> None:
        """COMMAND_LONG through MavlinkDirect; the vehicle's MAV_RESULT decides."""
        p = await self._p(name)
        cfg = self._conn.config
        padded = [*map(float, params), *([0.0] * (7 - len(params)))]
        fields: dict[str, float] = {"target_system": self._sysid, "target_component": self._compid,
                  "command": command, "confirmation": 0}  # fmt: skip
        fields.update({f"param{i + 1}": v for i, v in enumerate(padded)})
        msg = MavlinkMessage("COMMAND_LONG", cfg.gcs_sysid, cfg.gcs_compid, self._sysid,
                             self._compid, json.dumps(fields))  # fmt: skip

        async def once() -> str:
            result, ack = await self._bridge.call(
                lambda cb: p.direct.send_command_async(msg, cb),
                timeout_s=self._call_timeout_s, what=name, sysid=self._sysid,
            )  # fmt: skip
            if result != MavlinkDirectResult.SUCCESS:
                return str(result.name)
            code = json.loads(ack.fields_json or "{}").get("result", -1)
            return "SUCCESS" if code == 0 else enum_name("MAV_RESULT", code)

        async with self._command_lock:
            await self._attempts(name, once, retries=cfg.command_retries, done=done)

    async def request_data_stream(self, stream_id: int, rate_hz: int) -> None:
        # MAVSDK asks for its streams by SET_MESSAGE_INTERVAL itself; this backend is PX4's
        raise LinkError(f"request_data_stream on vehicle {self._sysid}: not with the MAVSDK "
                        "backend (use --backend pymavlink)", command="request_data_stream",
                        sysid=self._sysid, result="UNSUPPORTED")  # fmt: skip

    # --- parameters ---------------------------------------------------------------------------
    async def param_get(self, name: str) -> float | int:
        label = f"param_get({name})"
        p = await self._p(label)
        known = self._param_is_int.get(name)
        for as_int in (True, False) if known is None else (known,):
            fn = p.param.get_param_int if as_int else p.param.get_param_float
            try:
                value = await self._param_call(label, fn, name)
            except ParamError as exc:
                if exc.result == ParamResult.WRONG_TYPE and known is None and as_int:
                    continue  # a float parameter: ask again as one
                raise self._param_error(label, exc) from None
            self._param_is_int[name] = as_int
            return int(value) if as_int else float(value)
        raise AssertionError("unreachable: the float attempt returns or raises")

    async def param_set(self, name: str, value: float) -> float | int:
        label = f"param_set({name})"
        p = await self._p(label)
        if name not in self._param_is_int:
            await self.param_get(name)  # learn its type
        arg: float | int
        if self._param_is_int[name]:
            if not (math.isfinite(value) and value == int(value)):
                raise ValueError(f"{name} is an integer parameter, got {value}")
            fn, arg = p.param.set_param_int, int(value)
        else:
            fn, arg = p.param.set_param_float, float(value)
        try:
            await self._param_call(label, fn, name, arg)
        except ParamError as exc:
            raise self._param_error(label, exc) from None
        return await self.param_get(name)  # what the vehicle holds now

    async def _param_call(self, label: str, fn: Callable[..., Any], *args: Any) -> Any:
        """A blocking Param call; TIMEOUT retried ``param_retries`` times."""
        retries = self._conn.config.param_retries
        for attempt in range(retries + 1):
            try:
                return await self._bridge.call_blocking(
                    fn, *args, timeout_s=self._call_timeout_s, what=label, sysid=self._sysid
                )
            except ParamError as exc:
                if exc.result != ParamResult.TIMEOUT or attempt == retries:
                    raise
            except LinkTimeoutError:
                if attempt == retries:
                    raise
        raise AssertionError("unreachable")

    def _param_error(self, label: str, exc: Any) -> LinkError:
        result = str(exc.result.name)
        cls = LinkTimeoutError if result == "TIMEOUT" else ParamRejectedError
        return cls(
            f"{label} on vehicle {self._sysid}: {result} (MAVSDK {exc.origin})",
            command=label,
            sysid=self._sysid,
            result=result,
        )

    # --- missions -----------------------------------------------------------------------------
    async def upload_mission(
        self, items: Sequence[MissionItem], *, mission_type: MissionType = MissionType.MISSION
    ) -> None:
        label = "upload_mission" if mission_type is MissionType.MISSION else (
            f"upload_mission({mission_type.name.lower()})"
        )  # fmt: skip
        p = await self._p(label)
        wire = mission.wire_items(items, mission_type, self.strategy, self.latest().home)
        raw = [_raw_item(i, item, mission_type) for i, item in enumerate(wire)]
        start = getattr(p.mission, _UPLOADS[mission_type])
        cfg = self._conn.config
        bound_s = self._call_timeout_s * (len(raw) + 2)

        async def once() -> str:
            (result,) = await self._bridge.call(
                lambda cb: start(raw, cb), timeout_s=bound_s, what=label, sysid=self._sysid
            )
            return str(result.name)

        async with self._mission_lock:
            await self._attempts(
                label, once, retries=cfg.mission_retries, rejection=MissionRejectedError
            )


def _raw_item(seq: int, item: MissionItem, mission_type: MissionType) -> Any:
    x, y = messages.lat_lon_int(item.lat_deg, item.lon_deg)
    # MAVSDK insists on one current item in a mission (CURRENT_INVALID otherwise).
    current = 1 if seq == 0 and mission_type is MissionType.MISSION else 0
    return RawItem(
        seq=seq, frame=messages.MISSION_FRAME[item.frame], command=item.command, current=current,
        autocontinue=1 if item.autocontinue else 0, param1=float(item.param1),
        param2=float(item.param2), param3=float(item.param3), param4=float(item.param4),
        x=x, y=y, z=float(item.alt_m), mission_type=int(mission_type),
    )  # fmt: skip


def _repeated(before: Counter[int], after: Counter[int]) -> bool:
    """Whether some command went out more than once between the two counts."""
    return any(n - before[cmd] > 1 for cmd, n in after.items())


def _text(msg: Any) -> str:
    text = msg.text
    return text.decode(errors="replace") if isinstance(text, bytes) else str(text)
