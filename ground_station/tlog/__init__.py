"""Tlogs: a tolerant, fast reader, a crash-safe writer, and the replay / report verbs."""

from ground_station.tlog.dialect import Dialect, load_dialect
from ground_station.tlog.errors import TlogError
from ground_station.tlog.reader import TlogChunk, TlogReader, TlogRecord, TlogStats, read_tlog
from ground_station.tlog.writer import TlogWriter, wall_clock_us

__all__ = [
    "Dialect",
    "TlogChunk",
    "TlogError",
    "TlogReader",
    "TlogRecord",
    "TlogStats",
    "TlogWriter",
    "load_dialect",
    "read_tlog",
    "wall_clock_us",
]
