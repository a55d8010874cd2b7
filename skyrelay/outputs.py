"""Outputs written whole or not at all: a temporary file beside the target, fsync, rename.

A kill (SIGKILL, a power cut) in the middle of a write leaves the previous file or the new
one, never a truncated one. What a crash can leave behind is the temporary file itself,
``.NAME.partial-PID``, which no reader takes for an output. Every verb writes its
report.json, report.md, pictures and ``.plan`` through here.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import IO, Any, Protocol


class _Figure(Protocol):
    def savefig(self, fname: IO[bytes], **kwargs: Any) -> None: ...


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` (str: UTF-8) to ``path`` atomically; OSError if it cannot be."""
    payload = data.encode("utf-8") if isinstance(data, str) else data
    with _replacing(path) as handle:
        handle.write(payload)


def save_figure(fig: _Figure, path: Path, **savefig: Any) -> None:
    """``fig.savefig`` to ``path`` atomically (the format from the suffix)."""
    fmt = path.suffix.lstrip(".").lower() or "png"
    if fmt == "png":
        # zlib level 1: a quarter of level 6's time for a file 16 % larger (a 960 px
        # hillshade: 0.1 s against 0.37 s, most of what a plan's pictures cost to write)
        savefig.setdefault("pil_kwargs", {"compress_level": 1})
    with _replacing(path) as handle:
        fig.savefig(handle, format=fmt, **savefig)


@contextlib.contextmanager
def _replacing(path: Path) -> Any:
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    try:
        with partial.open("wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(partial, path)
    except BaseException:
        with contextlib.suppress(OSError):
            partial.unlink()
        raise
    _sync_folder(path.parent)


def _sync_folder(folder: Path) -> None:
    """The rename itself survives a power cut only once the folder is synced."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
