"""Writing tlogs: each record one ``os.write`` of timestamp + packet, so nothing is lost.

The record (8-byte big-endian microsecond UNIX timestamp, then the raw packet) goes to
the kernel in one unbuffered write on an ``O_APPEND`` descriptor: when the process is
killed, every record that ``write`` returned from is in the file, and no record is ever
half written by us. A write is a few microseconds into the page cache, cheap enough to
call from an asyncio loop for every packet in both directions (the ground station's
``mission.tlog``); it never waits for the disk (``close(fsync=True)`` does, once).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import TracebackType
from typing import Self

from ground_station.tlog.errors import TlogError

_MAGICS = (0xFE, 0xFD)
_MAX_TS = 1 << 63  # the reader keeps timestamps as int64


def _record(timestamp_us: int, packet: bytes | bytearray | memoryview) -> bytes:
    raw = bytes(packet)
    if not raw or raw[0] not in _MAGICS:
        head = raw[:1].hex() or "empty"
        raise ValueError(f"not a MAVLink packet (first byte {head}, expected fe or fd)")
    if not 0 <= timestamp_us < _MAX_TS:
        raise ValueError(f"timestamp_us must be within [0, 2**63), got {timestamp_us}")
    return timestamp_us.to_bytes(8, "big") + raw


def wall_clock_us() -> int:
    """Microseconds since the UNIX epoch (the tlog convention)."""
    return time.time_ns() // 1000


class TlogWriter:
    """Append-only tlog writer; usable as a (sync or async) context manager.

    ``clock`` returns the timestamp in microseconds for records written without one
    (default: the wall clock, as Mission Planner and MAVProxy do).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        append: bool = False,
        clock: Callable[[], int] = wall_clock_us,
    ) -> None:
        self.path = Path(path)
        self._clock = clock
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | (0 if append else os.O_TRUNC)
        try:
            self._fd: int | None = os.open(self.path, flags, 0o644)
        except OSError as exc:
            raise TlogError(f"{self.path}: cannot open for writing: {exc.strerror}") from None
        self.records_written = 0
        self.bytes_written = 0

    @property
    def closed(self) -> bool:
        return self._fd is None

    def write(
        self, packet: bytes | bytearray | memoryview, timestamp_us: int | None = None
    ) -> None:
        """Append one MAVLink packet (as sent or received, byte for byte)."""
        ts = self._clock() if timestamp_us is None else timestamp_us
        self._write(_record(ts, packet))
        self.records_written += 1

    def write_many(self, records: Iterable[tuple[int, bytes | bytearray | memoryview]]) -> None:
        """Append several (timestamp_us, packet) records in one write (a small batch)."""
        parts = [_record(ts, packet) for ts, packet in records]
        if parts:
            self._write(b"".join(parts))
            self.records_written += len(parts)

    def _write(self, data: bytes) -> None:
        if self._fd is None:
            raise TlogError(f"{self.path}: write after close")
        view = memoryview(data)
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
        except OSError as exc:
            raise TlogError(f"{self.path}: write failed: {exc.strerror}") from None
        self.bytes_written += len(data)

    def close(self, *, fsync: bool = False) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if fsync:
                os.fsync(fd)
        finally:
            os.close(fd)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
