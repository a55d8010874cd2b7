"""COMMAND_LONG with expect-before-send, a timeout and bounded, idempotent retries.

The COMMAND_ACK matcher is armed before the first byte goes out. Each retry resends the
same command with ``confirmation`` one higher (MAVLink's way of saying "this is a
repeat"). Because the first attempt may have worked and only its ACK was lost, a retry
is preceded by a look at the vehicle's state (``done``): if the effect is already there,
the command has succeeded and is not sent again, and a refusal that arrives for a retry
of an already-effective command (ArduCopter answers a second takeoff with FAILED) counts
as success too. IN_PROGRESS extends the wait instead of retrying.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ground_station.links import messages
from ground_station.links.codec import enum_name, mavlink
from ground_station.links.errors import CommandRejectedError, LinkTimeoutError

if TYPE_CHECKING:
    from ground_station.links.protocol import LinkWire

MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
REASON_GRACE_S = 0.1  # how long a refusal waits for the vehicle's STATUSTEXT reason


def said(texts: list[str]) -> str:
    """The vehicle's STATUSTEXTs during a request, for the error message."""
    return f"; the vehicle said: {' | '.join(texts[-3:])}" if texts else ""


async def command_long(
    conn: LinkWire,
    sysid: int,
    compid: int,
    command: int,
    params: tuple[float, ...] = (),
    *,
    name: str,
    done: Callable[[], bool] | None = None,
) -> Any:
    """Send COMMAND_LONG and return its ACCEPTED COMMAND_ACK (None if ``done`` short-cut it).

    Raises CommandRejectedError (result DENIED, UNSUPPORTED, TEMPORARILY_REJECTED, FAILED,
    ...) or LinkTimeoutError (result TIMEOUT after 1 + command_retries attempts).
    """
    cfg = conn.config
    loop = asyncio.get_running_loop()
    own = cfg.gcs_sysid
    channel = conn.channel(sysid)

    def is_our_ack(m: Any) -> bool:
        if m.get_type() == "STATUSTEXT":
            return True
        # target_system is a MAVLink 2 extension: 0 from senders that do not fill it.
        return bool(m.command == command and m.target_system in (0, own))

    texts: list[str] = []
    attempts = 0
    with channel.subscribe({"COMMAND_ACK", "STATUSTEXT"}, is_our_ack) as sub:
        for attempt in range(cfg.command_retries + 1):
            if attempt > 0 and done is not None and done():
                return None  # the earlier attempt worked; only its ACK went missing
            attempts += 1
            conn.send(
                sysid, messages.command_long(sysid, compid, command, params, confirmation=attempt)
            )
            deadline = loop.time() + cfg.command_timeout_s
            while (msg := await sub.get(deadline)) is not None:
                if msg.get_type() == "STATUSTEXT":
                    texts.append(_text(msg))
                    continue
                if msg.result == MAV_RESULT_ACCEPTED:
                    return msg
                if msg.result == MAV_RESULT_IN_PROGRESS:
                    deadline = loop.time() + cfg.in_progress_timeout_s
                    continue
                if attempt > 0 and done is not None and done():
                    return None
                # The reason (STATUSTEXT "PreArm: ...") may trail the ACK by a moment.
                grace = loop.time() + REASON_GRACE_S
                while (more := await sub.get(grace)) is not None:
                    if more.get_type() == "STATUSTEXT":
                        texts.append(_text(more))
                result = enum_name("MAV_RESULT", msg.result)
                raise CommandRejectedError(
                    f"{name} on vehicle {sysid}: {result}{said(texts)}",
                    command=name,
                    sysid=sysid,
                    result=result,
                )
    if done is not None and done():
        return None
    raise LinkTimeoutError(
        f"{name} on vehicle {sysid}: no COMMAND_ACK after {attempts} attempts "
        f"of {cfg.command_timeout_s:g} s{said(texts)}",
        command=name,
        sysid=sysid,
        attempts=attempts,
    )


def _text(msg: Any) -> str:
    text = msg.text
    return text.decode(errors="replace") if isinstance(text, bytes) else str(text)
