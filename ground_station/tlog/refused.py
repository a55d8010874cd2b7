"""The marks of a tlog's refused frames: ``mission.tlog.refused`` beside ``mission.tlog``.

The ground station keeps every frame it receives in the tlog, byte for byte, also those
it did not believe (a frame claiming a pinned system id from another address, one that
fails the signing check). A tlog record has no room for a mark, so the marks live beside
it: one line per refused record, its byte offset in the tlog in decimal. ``skyrelay
report`` reads them and leaves those records out of every vehicle's series; other tools
(MAVProxy, mavlogdump) read the tlog as it is. Each mark is one ``os.write`` on an
``O_APPEND`` descriptor, as the tlog's records are, so a killed run keeps them all.
"""

from __future__ import annotations

import os
from pathlib import Path

from ground_station.tlog.errors import TlogError

SUFFIX = ".refused"


def marks_path(tlog: str | os.PathLike[str]) -> Path:
    path = Path(tlog)
    return path.with_name(path.name + SUFFIX)


class RefusedMarks:
    """Appends marks to ``<tlog>.refused``, created with the first one (none: no file)."""

    def __init__(self, tlog: str | os.PathLike[str]) -> None:
        self.path = marks_path(tlog)
        self._fd: int | None = None
        self.count = 0
        try:
            self.path.unlink()  # a previous run's marks would point into another tlog
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise TlogError(f"{self.path}: cannot remove: {exc.strerror}") from None

    def add(self, offset: int) -> None:
        self.add_many([offset])

    def add_many(self, offsets: list[int]) -> None:
        if not offsets:
            return
        if self._fd is None:
            flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND
            try:
                self._fd = os.open(self.path, flags, 0o644)
            except OSError as exc:
                raise TlogError(f"{self.path}: cannot open for writing: {exc.strerror}") from None
        data = "".join(f"{offset}\n" for offset in offsets).encode()
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view) :]
        except OSError as exc:
            raise TlogError(f"{self.path}: write failed: {exc.strerror}") from None
        self.count += len(offsets)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def read_marks(tlog: str | os.PathLike[str]) -> frozenset[int]:
    """The refused records' byte offsets (empty without a marks file); TlogError naming
    the file and line for a line that is not a non-negative integer."""
    path = marks_path(tlog)
    try:
        text = path.read_text(encoding="ascii")
    except FileNotFoundError:
        return frozenset()
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not ASCII text"
        raise TlogError(f"{path}: cannot read: {why}") from None
    offsets = set()
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        if not line.strip().isdigit():
            raise TlogError(f"{path}:{number}: expected a byte offset, got {line[:40]!r}")
        offsets.add(int(line))
    return frozenset(offsets)
