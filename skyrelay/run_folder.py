"""An output folder that holds one run at a time: claimed, cleared, released.

Every verb that writes into ``--out`` claims the folder first (:func:`claim`):

- a lock file, ``.skyrelay-run.json`` (who holds it: verb, pid, host, start time), is
  created; a run still going in the same folder (its pid alive on this host) makes the
  claim fail with :class:`FolderBusyError`;
- what an earlier run left there (the known output names only: a folder that also holds
  the user's own files keeps them) is moved into ``previous/<that run's time>/``, so that
  what lies in the folder always belongs to one run and nothing is deleted. A lock left
  behind (the run was killed) or a ``mission.tlog`` without a ``report.json`` marks that
  run as interrupted: its folder is named ``<time>-interrupted`` and the claim says so.

A run that cannot finish its report (SIGINT/SIGTERM, a fault) writes a ``report.json``
with ``"status": "interrupted"`` instead (:meth:`RunFolder.mark_interrupted`), then
releases the lock. Every file is written atomically (skyrelay/outputs.py), so a report.json
is absent, complete, or such a marker, never truncated.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

from skyrelay.errors import RuntimeFaultError
from skyrelay.outputs import write_atomic

LOCK_NAME = ".skyrelay-run.json"
PREVIOUS = "previous"
# What any verb writes into --out; only these are moved aside (the union over the verbs:
# a folder belongs to one run, whichever verb made it).
OUTPUT_PATTERNS = (
    "report.json",
    "report.md",
    "top_view.png",
    "convergence.png",
    "track_map.png",
    "altitude_speed.png",
    "link_quality.png",
    "chain.png",
    "mission.tlog",
    "fleet.log",
    "netem.log",
    "netem.json",
    "*.plan",
    ".*.partial-*",  # a temporary file a killed writer left (skyrelay/outputs.py)
)


class FolderBusyError(RuntimeFaultError):
    """Another run, still going, holds the folder."""


class FolderUnwritableError(RuntimeFaultError):
    """The folder cannot be created or written."""


@dataclass(frozen=True)
class Previous:
    """What :func:`claim` found of an earlier run and where it went."""

    moved_to: Path
    interrupted: bool
    why: str  # for an interrupted run: how it was recognised


@dataclass
class RunFolder:
    """A claimed output folder; :meth:`release` when the run is over."""

    path: Path
    verb: str
    started_utc: str
    previous: Previous | None = None
    _released: bool = False

    def notice(self, prog: str) -> str | None:
        """One line about what the claim moved aside, or None."""
        p = self.previous
        if p is None:
            return None
        if p.interrupted:
            return (
                f"{prog}: {self.path}: an interrupted run ({p.why}); its files moved to "
                f"{p.moved_to}"
            )
        return f"{prog}: {self.path}: the previous run's files moved to {p.moved_to}"

    def mark_interrupted(self, reason: str, **extra: Any) -> None:
        """report.json saying this run ended without its report (best effort: a folder
        that cannot be written keeps what it has)."""
        marker = {
            "status": "interrupted",
            "reason": reason,
            "verb": self.verb,
            "started_utc": self.started_utc,
            "ended_utc": _now(),
            **extra,
        }
        with contextlib.suppress(OSError):
            write_atomic(self.path / "report.json", json.dumps(marker, indent=1) + "\n")

    def end(self, why: str, **extra: Any) -> None:
        """The run is over: the marker if it wrote no report.json (``why`` it ended), then
        :meth:`release`."""
        if not (self.path / "report.json").exists():
            self.mark_interrupted(why, **extra)
        self.release()

    def release(self) -> None:
        """Remove the lock (once); the folder then holds a finished run."""
        if not self._released:
            self._released = True
            with contextlib.suppress(OSError):
                (self.path / LOCK_NAME).unlink()


@contextlib.contextmanager
def interrupt_on_sigterm() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt, as Ctrl-C does, so that a synchronous verb leaves
    its marker either way (a no-op off the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def claim_out(folder: Path, verb: str, prog: str, *, keep: tuple[Path, ...] = ()) -> RunFolder:
    """:func:`claim` for a verb's ``--out``: a folder that cannot be written or is held is a
    runtime fault naming it (exit 3 through skyrelay/errors.py), and what the claim moved
    aside is said on stderr."""
    try:
        run = claim(folder, verb, keep=keep)
    except OSError as exc:
        raise FolderUnwritableError(
            f"--out {folder}: cannot write it: {exc.strerror or exc}"
        ) from None
    if (line := run.notice(prog)) is not None:
        print(line, file=sys.stderr)
    return run


def claim(folder: Path, verb: str, *, keep: tuple[Path, ...] = ()) -> RunFolder:
    """Claim ``folder`` (created) for a run of ``verb``; ``keep`` are files the run reads
    (never moved). FolderBusyError if a live run holds it, OSError if it cannot be
    written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    held = _read_lock(lock)
    if held is not None and _alive(held):
        raise FolderBusyError(
            f"--out {folder}: in use by another run ({_who(held)}); wait for it or pick "
            "another folder"
        )
    started = _now()
    me = {"verb": verb, "pid": os.getpid(), "pid_start": _pid_start(os.getpid()),
          "host": socket.gethostname(), "started_utc": started}  # fmt: skip
    previous = _move_aside(folder, held, keep)
    try:  # exclusive: of two runs started at once, one claims the folder
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        raise FolderBusyError(f"--out {folder}: claimed by another run just now") from None
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        handle.write(json.dumps(me) + "\n")
        handle.flush()
        os.fsync(handle.fileno())
    return RunFolder(folder, verb, started, previous)


def adopt(folder: Path, verb: str) -> RunFolder:
    """A folder another process of this run has claimed (``skyrelay sil`` for its ground
    station): written into, not cleared, and its lock left to the claimer."""
    Path(folder).mkdir(parents=True, exist_ok=True)
    return RunFolder(Path(folder), verb, _now(), None, _released=True)


def _move_aside(
    folder: Path, held: dict[str, Any] | None, keep: tuple[Path, ...]
) -> Previous | None:
    kept = {k.resolve() for k in keep}
    found = [
        p
        for p in sorted(folder.iterdir())
        if p.is_file()
        and any(fnmatch(p.name, pat) for pat in OUTPUT_PATTERNS)
        and p.resolve() not in kept
    ]
    lock = folder / LOCK_NAME
    if not found and held is None:
        return None
    names = {p.name for p in found}
    if held is not None:
        why = f"{_who(held)}, left its lock"
    elif "mission.tlog" in names and "report.json" not in names:
        why = "a mission.tlog without a report.json"
    else:
        why = ""
    when = held.get("started_utc") if held is not None else None
    if not isinstance(when, str) or not when:
        newest = max((p.stat().st_mtime for p in found), default=None)
        when = _stamp(newest) if newest is not None else _now()
    stamp = when.replace(":", "-")
    suffix = "-interrupted" if why else ""
    target = folder / PREVIOUS / f"{stamp}{suffix}"
    n = 2
    while target.exists():  # two runs of one second: the number first, the kind stays last
        target = folder / PREVIOUS / f"{stamp}-{n}{suffix}"
        n += 1
    target.mkdir(parents=True)
    for p in found:
        p.rename(target / p.name)
    if held is not None:
        with contextlib.suppress(OSError):
            lock.rename(target / LOCK_NAME)
    return Previous(target, bool(why), why)


def _read_lock(lock: Path) -> dict[str, Any] | None:
    """The lock's holder; {} for a lock that cannot be read (still a lock left behind)."""
    try:
        text = lock.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError:
        return {}
    try:
        held = json.loads(text)
    except ValueError:
        return {}
    return held if isinstance(held, dict) else {}


def _alive(held: dict[str, Any]) -> bool:
    """Is the holder running? Only a pid on this host can be asked; a pid reused since
    (another process start time) is not the holder."""
    pid = held.get("pid")
    if not isinstance(pid, int) or pid <= 0 or held.get("host") != socket.gethostname():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    start = held.get("pid_start")
    return start is None or _pid_start(pid) in (None, start)


def _pid_start(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (Linux), None elsewhere."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (IndexError, ValueError):
        return None


def _who(held: dict[str, Any]) -> str:
    verb, pid, when = held.get("verb"), held.get("pid"), held.get("started_utc")
    if verb is None and pid is None:
        return "an unreadable lock"
    return f"skyrelay {verb}, pid {pid}, started {when}"


def _now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _stamp(epoch_s: float) -> str:
    return datetime.fromtimestamp(epoch_s, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
