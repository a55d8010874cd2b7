"""Replaying a tlog: the records of a time window, at their recorded pace scaled by X.

The pacing is a pure schedule over record timestamps (``ReplaySchedule``) driven by an
injected :class:`Clock`, so tests run it on a virtual clock; the sinks (UDP, MQTT) are
the caller's. Record ``i`` is due ``offset_i / speed`` seconds after the start, where
``offset_i`` is its log time since the first selected record with every gap clamped to
``[0, max_gap_s]``: a clock that jumped back does not stall the replay and an hour of
silence in the log does not hang it.
"""

from __future__ import annotations

import asyncio
import math
import os
import time
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ground_station.tlog.reader import DecodeSpec, TlogReader, TlogRecord, TlogStats
from ground_station.tlog.refused import read_marks

ReplaySource = str | os.PathLike[str] | bytes

YIELD_EVERY = 256  # at --speed max, let other tasks (MQTT) run this often


class Clock(Protocol):
    """Seconds on a monotonic clock, and waiting for a moment on it."""

    def now(self) -> float: ...

    async def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    def now(self) -> float:
        return time.monotonic()

    async def sleep_until(self, t: float) -> None:
        await asyncio.sleep(max(0.0, t - time.monotonic()))


@dataclass(frozen=True, slots=True)
class ReplayWindow:
    """Which records to replay: seconds from the log's first record, and system ids."""

    from_s: float = 0.0
    to_s: float = math.inf
    sysids: frozenset[int] = frozenset()  # empty: every system

    def __post_init__(self) -> None:
        if not self.from_s >= 0:
            raise ValueError(f"--from must be >= 0 s, got {self.from_s}")
        if not self.to_s > self.from_s:
            raise ValueError(f"--to-time ({self.to_s} s) must be after --from ({self.from_s} s)")
        bad = sorted(s for s in self.sysids if not 0 < s < 256)
        if bad:
            raise ValueError(f"--sysid must be within 1..255, got {bad[0]}")


@dataclass(frozen=True, slots=True)
class LogSpan:
    """First and last timestamp of a log and its record count (one fast pass)."""

    first_us: int
    last_us: int
    records: int

    @property
    def duration_s(self) -> float:
        return (self.last_us - self.first_us) * 1e-6


def log_span(source: ReplaySource) -> LogSpan | None:
    """The span of a log (None when it holds no record), without decoding anything."""
    first = last = None
    count = 0
    for chunk in TlogReader(source).chunks():
        if first is None:
            first = int(chunk.timestamps_us[0])
        last = int(chunk.timestamps_us[-1])
        count += len(chunk)
    if first is None or last is None:
        return None
    return LogSpan(first, last, count)


class ReplaySchedule:
    """Due times of records, in seconds after the replay started."""

    def __init__(self, speed: float, *, max_gap_s: float = 60.0) -> None:
        if not (speed > 0 and math.isfinite(speed)) and speed != math.inf:
            raise ValueError(f"speed must be positive, got {speed}")
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive, got {max_gap_s}")
        self.speed = speed
        self.max_gap_us = max_gap_s * 1e6
        self._prev_us: int | None = None
        self._offset_us = 0.0

    def due_s(self, timestamp_us: int) -> float:
        """Seconds after the start at which the record stamped ``timestamp_us`` is due."""
        if self._prev_us is not None:
            gap = timestamp_us - self._prev_us
            self._offset_us += min(max(gap, 0), self.max_gap_us)
        self._prev_us = timestamp_us
        return 0.0 if self.speed == math.inf else self._offset_us * 1e-6 / self.speed

    @property
    def log_elapsed_s(self) -> float:
        return self._offset_us * 1e-6


@dataclass(slots=True)
class ReplaySummary:
    packets_sent: int = 0
    outside_window: int = 0
    other_sysids: int = 0
    refused: int = 0  # marked refused by the ground station that recorded them
    log_elapsed_s: float = 0.0
    wall_s: float = 0.0
    stats: TlogStats = field(default_factory=TlogStats)

    @property
    def skipped(self) -> int:
        """Records not sent (time window, sysid filter) plus packets the reader dropped."""
        return (self.outside_window + self.other_sysids + self.refused + self.stats.bad_crc
                + self.stats.truncated)  # fmt: skip


def select(
    records: Iterator[TlogRecord], window: ReplayWindow, first_us: int, summary: ReplaySummary
) -> Iterator[TlogRecord]:
    """The records of ``window``, counting those left out."""
    lo_us = first_us + window.from_s * 1e6
    hi_us = first_us + window.to_s * 1e6 if window.to_s != math.inf else np.inf
    sysids = window.sysids
    for rec in records:
        # no early exit past the window: real logs' timestamps are not strictly monotonic
        if not lo_us <= rec.timestamp_us <= hi_us:
            summary.outside_window += 1
            continue
        if sysids and rec.sysid not in sysids:
            summary.other_sysids += 1
            continue
        yield rec


def _believed(
    reader: TlogReader, marked: frozenset[int], summary: ReplaySummary
) -> Iterator[TlogRecord]:
    """The records but those the recording ground station refused (never re-sent: a
    spoof replayed, or re-signed, would be believed where it was not)."""
    if not marked:
        yield from reader
        return
    for offset, rec in reader.located():
        if offset in marked:
            summary.refused += 1
        else:
            yield rec


def _stats_of(reader: TlogReader) -> TlogStats:
    for _ in reader:
        pass
    return reader.stats


async def replay(
    source: ReplaySource,
    sinks: Collection[Callable[[TlogRecord], None]],
    *,
    speed: float,
    window: ReplayWindow = ReplayWindow(),
    decode: DecodeSpec = (),
    dialect: str = "ardupilotmega",
    max_gap_s: float = 60.0,
    clock: Clock | None = None,
    progress: Callable[[float], None] | None = None,
) -> ReplaySummary:
    """Send the window's records to every sink at ``speed`` times their recorded pace.

    ``source`` is read twice (a fast pass for the log's start time, then the replay), so
    it is a path or bytes, not a stream.

    Sinks are called synchronously with each record (a UDP send, an MQTT state update);
    ``progress`` gets the log seconds replayed so far, now and then.
    """
    clock = clock or MonotonicClock()
    summary = ReplaySummary()
    reader = TlogReader(source, decode=decode, dialect=dialect)
    span = log_span(source)
    if span is None:  # nothing to send; say what the file held
        summary.stats = _stats_of(reader)
        return summary
    schedule = ReplaySchedule(speed, max_gap_s=max_gap_s)
    start = clock.now()
    n = 0
    marked = read_marks(source) if isinstance(source, str | os.PathLike) else frozenset()
    for rec in select(_believed(reader, marked, summary), window, span.first_us, summary):
        due = start + schedule.due_s(rec.timestamp_us)
        if due > clock.now():
            await clock.sleep_until(due)
        elif n % YIELD_EVERY == 0:
            await asyncio.sleep(0)
        for sink in sinks:
            sink(rec)
        n += 1
        if progress is not None and n % 64 == 0:
            progress(schedule.log_elapsed_s)
    if progress is not None:
        progress(schedule.log_elapsed_s)
    summary.packets_sent = n
    summary.log_elapsed_s = schedule.log_elapsed_s
    summary.wall_s = clock.now() - start
    summary.stats = reader.stats
    return summary
