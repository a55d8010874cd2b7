"""MavsdkBridge: one MAVSDK (native binding, 4.x) instance riding a ``MavlinkConnection``.

MAVSDK gets a ``raw://`` connection: every packet our socket accepts is passed in
(``MavlinkConnection.raw_tap``), and every packet MAVSDK wants to send comes back out
through ``MavlinkConnection.send_raw``, re-stamped with our sequence numbers. So one UDP
socket, one GCS identity (MAVSDK is configured as system 255 / component 190, as the
pymavlink link is: ArduPilot's SYSID_MYGCS default, not MAVSDK's 245), and the tlog, the
loss statistics and the raw SYS_STATUS bits are the same as with the pymavlink link.

No MAVSDK call is awaited unbounded. Requests go through the plugins' callback
(``*_async``) variants and are awaited with a timeout (``call``); the few that only
exist blocking run on a daemon thread of their own (``call_blocking``), so a call MAVSDK
never returns cannot hold up the event loop or the interpreter's exit. (The asyncio
wrappers in ``mavsdk.asyncio`` use the loop's default executor, whose threads
``asyncio.run`` joins at exit without a limit.) MAVSDK calls us back on its own threads;
everything that touches the loop goes through ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import logging
import threading
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from mavsdk.component_type import ComponentType
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.mavsdk import Configuration, Mavsdk

from ground_station.links.codec import mavlink
from ground_station.links.errors import EndpointError, LinkTimeoutError

if TYPE_CHECKING:
    from ground_station.links.transport import MavlinkConnection

_T = TypeVar("_T")
System = Any  # mavsdk.system.System (the binding ships no type information)

# Streamed telemetry MAVSDK has no use for here (its Telemetry plugin is not used: state
# comes from our tracker). Parsing it is most of MAVSDK's cost -- at --speedup 20 a
# vehicle streams ~1000 packets a second -- so it is not passed in. Protocol traffic
# (HEARTBEAT, COMMAND_ACK, PARAM_*, MISSION_*, STATUSTEXT, AUTOPILOT_VERSION, ...) is.
SKIPPED_MESSAGES = frozenset({
    "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION",
    "GPS_RAW_INT", "VFR_HUD", "SYS_STATUS", "BATTERY_STATUS", "POSITION_TARGET_GLOBAL_INT",
    "POSITION_TARGET_LOCAL_NED", "SCALED_IMU", "SCALED_IMU2", "RAW_IMU", "HIGHRES_IMU",
    "SCALED_PRESSURE", "SERVO_OUTPUT_RAW", "RC_CHANNELS", "ALTITUDE", "ESTIMATOR_STATUS",
    "VIBRATION", "NAV_CONTROLLER_OUTPUT", "EKF_STATUS_REPORT", "AHRS", "AHRS2", "ODOMETRY",
    "SYSTEM_TIME", "POWER_STATUS", "MEMINFO",
})  # fmt: skip
_SKIPPED_IDS = frozenset(
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    for name in SKIPPED_MESSAGES
    if hasattr(mavlink, f"MAVLINK_MSG_ID_{name}")
)

_COMMANDS = frozenset({"COMMAND_LONG", "COMMAND_INT"})

_mavsdk_log = logging.getLogger("ground_station.links.mavsdk")
_LOG_LEVELS = {
    LogLevel.DEBUG: logging.DEBUG,
    LogLevel.INFO: logging.DEBUG,  # "MAVSDK version ...", "Discovered component ..."
    LogLevel.WARN: logging.WARNING,
    LogLevel.ERROR: logging.ERROR,
}
_log_state = {"routed": False}
_log_lock = threading.Lock()


def _route_mavsdk_log() -> None:
    """MAVSDK prints to stdout by default; send its lines to Python logging instead.

    Process-wide in MAVSDK, so done once, when the first bridge opens (not at import).
    """
    with _log_lock:
        if _log_state["routed"]:
            return

        def handler(level: LogLevel, message: str, file: str | None, line: int) -> bool:
            _mavsdk_log.log(_LOG_LEVELS.get(level, logging.INFO), "%s", message)
            return True  # handled: no default print

        log_subscribe(handler)
        _log_state["routed"] = True


def _resolve(fut: asyncio.Future[Any], value: Any) -> None:
    if not fut.done():
        fut.set_result(value)


def _fail(fut: asyncio.Future[Any], exc: BaseException) -> None:
    if not fut.done():
        fut.set_exception(exc)


class MavsdkBridge:
    """The MAVSDK instance of one endpoint; ``open`` after the connection, ``close`` before."""

    def __init__(self, conn: MavlinkConnection, *, logger: logging.Logger) -> None:
        self._conn = conn
        self._log = logger
        self._mavsdk: Any = None
        self._out_handle: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self._systems: dict[int, System] = {}
        self._inflight: set[asyncio.Future[None]] = set()  # blocking calls' threads
        self.packets_in = self.packets_out = self.skipped_in = 0
        # (target system, MAV_CMD) -> COMMAND_LONG / COMMAND_INT packets MAVSDK sent: MAVSDK
        # repeats an unanswered command by itself, and a link must know when it did
        self.commands_out: Counter[tuple[int, int]] = Counter()
        self._out: list[bytes] = []
        self._out_lock = threading.Lock()
        self._drain_scheduled = False

    # --- lifetime ---------------------------------------------------------------------------
    def open(self) -> None:
        cfg = self._conn.config
        self._loop = asyncio.get_running_loop()
        _route_mavsdk_log()
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        config.system_id = cfg.gcs_sysid
        config.component_id = cfg.gcs_compid
        self._mavsdk = Mavsdk(config)
        # Not wrapped by the binding: MAVSDK's request timeout (it retries 3 times on it).
        lib = self._mavsdk._lib
        lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
        lib.mavsdk_set_timeout_s.restype = None
        lib.mavsdk_set_timeout_s(self._mavsdk._handle, cfg.command_timeout_s)
        try:
            self._mavsdk.add_any_connection_with_handle("raw://")
        except Exception as exc:
            self._mavsdk.destroy()
            raise EndpointError(
                f"MAVSDK refused its raw connection for {self._conn.endpoint}: {exc}",
                command="open",
                result="OPEN_FAILED",
            ) from exc
        self._out_handle = self._mavsdk.subscribe_raw_bytes_to_be_sent(self._on_out)
        self._conn.raw_tap = self._on_in

    @property
    def closed(self) -> bool:
        return self._closed

    async def close(self, timeout_s: float = 10.0) -> None:
        """Stop the traffic both ways, let blocking calls end, destroy MAVSDK (it joins its
        own threads). A blocking call still inside MAVSDK would use freed plugins, so it
        gets ``timeout_s`` to return first."""
        if self._closed:
            return
        self._closed = True
        self._conn.raw_tap = None
        self._systems.clear()
        if self._inflight:
            _, pending = await asyncio.wait(self._inflight, timeout=timeout_s)
            if pending:
                self._log.warning("%d MAVSDK calls still running at close", len(pending))
        if self._mavsdk is not None:
            if self._out_handle is not None:
                self._mavsdk.unsubscribe_raw_bytes_to_be_sent(self._out_handle)
            self._mavsdk.destroy()

    # --- traffic ------------------------------------------------------------------------------
    def _on_in(self, raw: bytes) -> None:
        if self._closed:
            return
        msg_id = raw[7] | (raw[8] << 8) | (raw[9] << 16) if raw[0] == 0xFD else raw[5]
        if msg_id in _SKIPPED_IDS:
            self.skipped_in += 1
            return
        self._mavsdk.pass_received_raw_bytes(raw)
        self.packets_in += 1

    def _on_out(self, data: bytes) -> None:
        # On a MAVSDK thread (or inside one of our calls): queue for the loop, in order,
        # waking it once per batch rather than once per packet.
        loop = self._loop
        if self._closed or loop is None:
            return
        with self._out_lock:
            self._out.append(data)
            if self._drain_scheduled:
                return
            self._drain_scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop is closed: we are shutting down
            loop.call_soon_threadsafe(self._drain)

    def _drain(self) -> None:
        with self._out_lock:
            batch, self._out = self._out, []
            self._drain_scheduled = False
        if self._closed:
            return
        for data in batch:
            try:
                msg = self._conn.send_raw(data)
            except (OSError, RuntimeError) as exc:
                self._log.warning("%s: MAVSDK packet not sent: %s", self._conn.endpoint, exc)
                continue
            self.packets_out += 1
            if msg is not None and msg.get_type() in _COMMANDS:
                self.commands_out[msg.target_system, msg.command] += 1

    def commands_to(self, sysid: int) -> Counter[int]:
        """MAV_CMD -> how many COMMAND_LONG / COMMAND_INT packets MAVSDK has sent ``sysid``."""
        return Counter({cmd: n for (s, cmd), n in self.commands_out.items() if s == sysid})

    # --- systems ------------------------------------------------------------------------------
    async def system(self, sysid: int, timeout_s: float) -> System:
        """MAVSDK's System for ``sysid``, once MAVSDK has discovered it."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while sysid not in self._systems:
            if self._closed:
                raise RuntimeError("the MAVSDK bridge is closed")
            for system in self._mavsdk.get_systems():
                self._systems.setdefault(system.get_system_id(), system)
            if sysid in self._systems:
                break
            if loop.time() >= deadline:
                raise LinkTimeoutError(
                    f"MAVSDK on vehicle {sysid}: not discovered by MAVSDK within {timeout_s:g} s",
                    command="mavsdk_system",
                    sysid=sysid,
                )
            await asyncio.sleep(0.05)
        return self._systems[sysid]

    # --- calls --------------------------------------------------------------------------------
    async def call(
        self, start: Callable[[Callable[..., None]], None], *, timeout_s: float, what: str,
        sysid: int,
    ) -> tuple[Any, ...]:  # fmt: skip
        """Start a callback-style MAVSDK request, await its callback (args less user data)."""
        if self._closed:
            raise RuntimeError("the MAVSDK bridge is closed")
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[tuple[Any, ...]] = loop.create_future()

        def callback(*args: Any) -> None:
            with contextlib.suppress(RuntimeError):  # the loop is gone
                loop.call_soon_threadsafe(_resolve, fut, args[:-1])

        start(callback)
        return await self._bounded(fut, timeout_s, what, sysid)

    async def call_blocking(
        self, fn: Callable[..., Any], *args: Any, timeout_s: float, what: str, sysid: int
    ) -> Any:
        """A blocking MAVSDK request on a daemon thread of its own; its exception re-raised."""
        if self._closed:
            raise RuntimeError("the MAVSDK bridge is closed")
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Any] = loop.create_future()
        ended: asyncio.Future[None] = loop.create_future()  # the thread, not the caller
        self._inflight.add(ended)
        ended.add_done_callback(self._inflight.discard)

        def work() -> None:
            try:
                value = fn(*args)
            except Exception as exc:
                setter: Callable[..., None] = _fail
                outcome: Any = exc
            else:
                setter, outcome = _resolve, value
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(setter, fut, outcome)
                loop.call_soon_threadsafe(_resolve, ended, None)

        threading.Thread(target=work, name=f"mavsdk {what}", daemon=True).start()
        return await self._bounded(fut, timeout_s, what, sysid)

    @staticmethod
    async def _bounded(fut: asyncio.Future[_T], timeout_s: float, what: str, sysid: int) -> _T:
        try:
            return await asyncio.wait_for(fut, timeout_s)
        except TimeoutError:
            raise LinkTimeoutError(
                f"{what} on vehicle {sysid}: MAVSDK gave no answer within {timeout_s:g} s",
                command=what,
                sysid=sysid,
            ) from None
