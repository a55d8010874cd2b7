"""Tlogs: a tolerant, fast reader, a crash-safe writer, and the replay / report verbs.

The names load their module on first use: the ground station writes tlogs and should not
pay for the reader's compiled splitter (numba) at start-up.
"""

from __future__ import annotations

from skyrelay.lazy import lazy_getattr

_LAZY = {
    "Dialect": "ground_station.tlog.dialect",
    "load_dialect": "ground_station.tlog.dialect",
    "TlogError": "ground_station.tlog.errors",
    "TlogChunk": "ground_station.tlog.reader",
    "TlogReader": "ground_station.tlog.reader",
    "TlogRecord": "ground_station.tlog.reader",
    "TlogStats": "ground_station.tlog.reader",
    "read_tlog": "ground_station.tlog.reader",
    "TlogWriter": "ground_station.tlog.writer",
    "wall_clock_us": "ground_station.tlog.writer",
}
__all__ = sorted(_LAZY)  # noqa: PLE0605 - names resolved lazily by __getattr__


__getattr__ = lazy_getattr(__name__, _LAZY, globals())
