"""Tlogs: a tolerant, fast reader, a crash-safe writer, and the replay / report verbs."""

from ground_station.tlog.dialect import Dialect, load_dialect
from ground_station.tlog.errors import TlogError
from ground_station.tlog.reader import TlogChunk, TlogReader, TlogRecord, TlogStats, read_tlog

__all__ = [
    "Dialect",
    "TlogChunk",
    "TlogError",
    "TlogReader",
    "TlogRecord",
    "TlogStats",
    "load_dialect",
    "read_tlog",
]
