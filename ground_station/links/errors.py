"""The ``LinkError`` family: every link failure names the command, the system id and the result.

Results are MAVLink names without their enum prefix (``DENIED``, ``UNSUPPORTED``,
``TEMPORARILY_REJECTED``, ``MAV_MISSION_NO_SPACE`` becomes ``NO_SPACE``) or one of ours:
``TIMEOUT`` (no answer after every retry), ``NOT_CONFIRMED`` (acknowledged, but the
vehicle's state never showed the change), ``REJECTED`` (a parameter echoed back with a
different value), ``OPEN_FAILED`` (the endpoint could not be opened).
"""

from __future__ import annotations


class LinkError(Exception):
    """A vehicle link failed; ``command``, ``sysid`` and ``result`` say which, where and why."""

    def __init__(
        self, message: str, *, command: str, sysid: int | None = None, result: str = "FAILED"
    ) -> None:
        super().__init__(message)
        self.command = command
        self.sysid = sysid
        self.result = result


class CommandRejectedError(LinkError):
    """The vehicle answered, and the answer was no (COMMAND_ACK result other than ACCEPTED)."""


class LinkTimeoutError(LinkError):
    """No answer within the timeout after every retry (or the state change never showed)."""

    def __init__(
        self,
        message: str,
        *,
        command: str,
        sysid: int | None = None,
        result: str = "TIMEOUT",
        attempts: int = 1,
    ) -> None:
        super().__init__(message, command=command, sysid=sysid, result=result)
        self.attempts = attempts


class MissionRejectedError(LinkError):
    """A mission or fence upload ended with a MISSION_ACK other than ACCEPTED."""


class ParamRejectedError(LinkError):
    """PARAM_SET was echoed with another value than the one sent (read-only, clamped, ...)."""


class EndpointError(LinkError):
    """The UDP endpoint could not be opened (port in use, host not resolvable, ...)."""


def vehicle_label(sysid: int | None) -> str:
    return "vehicle ?" if sysid is None else f"vehicle {sysid}"
