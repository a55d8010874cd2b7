"""Reading tlogs: records (timestamp, raw packet, decoded message or None), tolerantly.

``TlogReader`` reads a path, bytes, or any binary stream in chunks, splits every chunk
with the compiled splitter of :mod:`ground_station.tlog.framing` (every CRC checked) and
decodes only the message types it was asked for. Damage is never raised: it is counted
in :class:`TlogStats` and the reader carries on from the next verified record. Record
times, which no CRC covers, are judged as well (:mod:`ground_station.tlog.times`): an
implausible or outlying time is replaced by its neighbours' and counted as repaired.

Three ways in, from convenient to fast:

- ``for rec in TlogReader(path, decode={"HEARTBEAT"})`` — every record, in order;
- ``reader.messages({"GLOBAL_POSITION_INT"})`` — only the records of those types,
  decoded, without creating Python objects for the others;
- ``reader.chunks()`` — numpy arrays per chunk (timestamps, msgids, sysids, seqs) for
  vectorised analysis such as counts by type or sequence gaps.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Collection, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from ground_station.tlog import framing as fr
from ground_station.tlog import times as tj
from ground_station.tlog.dialect import Decoder, Dialect, load_dialect
from ground_station.tlog.errors import TlogError

log = logging.getLogger(__name__)

Source = str | os.PathLike[str] | bytes | bytearray | memoryview | IO[bytes]
DecodeSpec = Collection[str] | Literal["all"]

DEFAULT_CHUNK = 1 << 22


class TlogRecord(NamedTuple):
    """One record: its timestamp, the packet's bytes as logged, and the decoded message.

    ``msg`` is a pymavlink message object when the record's type was asked for (and is
    in the dialect), else None.
    """

    timestamp_us: int
    packet: bytes
    msg: Any

    @property
    def timestamp_s(self) -> float:
        return self.timestamp_us * 1e-6

    @property
    def mavlink_version(self) -> int:
        return 1 if self.packet[0] == fr.MAGIC_V1 else 2

    @property
    def msgid(self) -> int:
        p = self.packet
        return p[5] if p[0] == fr.MAGIC_V1 else p[7] | (p[8] << 8) | (p[9] << 16)

    @property
    def seq(self) -> int:
        return self.packet[2] if self.packet[0] == fr.MAGIC_V1 else self.packet[4]

    @property
    def sysid(self) -> int:
        return self.packet[3] if self.packet[0] == fr.MAGIC_V1 else self.packet[5]

    @property
    def compid(self) -> int:
        return self.packet[4] if self.packet[0] == fr.MAGIC_V1 else self.packet[6]


@dataclass(frozen=True, slots=True)
class TlogStats:
    """What a pass over a log found, by kind. Only ``records`` were yielded."""

    bytes_read: int = 0
    records: int = 0
    unknown_id: int = 0  # records of ids the dialect lacks (yielded, msg None)
    bad_crc: int = 0  # whole packets with a CRC mismatch (skipped)
    garbage_bytes: int = 0  # bytes passed over while resynchronising
    resyncs: int = 0  # times the reader lost and found the record structure
    truncated: int = 0  # an incomplete record at the end of the data (0 or 1)
    truncated_bytes: int = 0
    signed: int = 0  # MAVLink 2 signed packets (signatures are not verified)
    decode_errors: int = 0  # verified packets pymavlink's class could not build
    repaired_times: int = 0  # records kept whose time was implausible or out of line
    empty: bool = False  # the source held no bytes at all

    @property
    def damaged(self) -> bool:
        return bool(
            self.bad_crc
            or self.garbage_bytes
            or self.truncated
            or self.decode_errors
            or self.repaired_times
        )

    def as_dict(self) -> dict[str, int | bool]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}

    def summary(self) -> str:
        parts = [f"{self.records} records"]
        for name in (
            "bad_crc",
            "unknown_id",
            "garbage_bytes",
            "resyncs",
            "truncated",
            "repaired_times",
        ):
            if getattr(self, name):
                parts.append(f"{getattr(self, name)} {name.replace('_', ' ')}")
        if self.empty:
            parts.append("empty file")
        return ", ".join(parts)


@dataclass(frozen=True, slots=True, eq=False)
class TlogChunk:
    """The records split from one buffer, as arrays (row i = record i of the chunk).

    ``starts`` index ``data``; ``offset`` is where ``data`` begins in the source.
    ``timestamps_us`` are the judged times (``flags & FLAG_TIME_REPAIRED``: replaced).
    """

    data: bytes = field(repr=False)
    offset: int
    starts: npt.NDArray[np.int64]
    timestamps_us: npt.NDArray[np.int64]
    lengths: npt.NDArray[np.int32]
    msgids: npt.NDArray[np.int32]
    flags: npt.NDArray[np.uint8]
    sysids: npt.NDArray[np.uint8]
    compids: npt.NDArray[np.uint8]
    seqs: npt.NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.starts.shape[0])

    def packet(self, i: int) -> bytes:
        start = int(self.starts[i]) + 8
        return self.data[start : start + int(self.lengths[i])]


class TlogReader:
    """Iterate the records of a tlog from a path, bytes or a binary stream.

    ``decode`` names the message types to decode (``"all"`` for every type the dialect
    knows); the others come with ``msg=None`` at almost no cost. ``stats`` describes the
    last (or current) pass. A path can be read many times; a stream once. ``now_us``: the
    UNIX time in microseconds that record times may not exceed by more than a day
    (default: the clock when the reader is made).
    """

    def __init__(
        self,
        source: Source,
        *,
        decode: DecodeSpec = (),
        dialect: str | Dialect = "ardupilotmega",
        chunk_size: int = DEFAULT_CHUNK,
        now_us: int | None = None,
    ) -> None:
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        self.dialect = dialect if isinstance(dialect, Dialect) else load_dialect(dialect)
        self._source = source
        self._chunk_size = chunk_size
        self._decode_all = decode == "all"
        names = [decode] if isinstance(decode, str) else list(decode)
        self._wanted = frozenset() if self._decode_all else self.dialect.ids_of(names)
        self._counters = np.zeros(fr.N_COUNTERS, np.int64)
        self._bytes_read = 0
        self._decode_errors = 0
        self._empty = False
        self._decoders: dict[int, Decoder | None] = {}
        now = round(time.time() * 1e6) if now_us is None else int(now_us)
        self._plausible_us = (tj.PLAUSIBLE_FROM_US, now + tj.FUTURE_SLACK_US)
        self._times = tj.new_state()

    @property
    def name(self) -> str:
        src = self._source
        if isinstance(src, str | os.PathLike):
            return os.fspath(src)
        return getattr(src, "name", "<stream>") if hasattr(src, "read") else "<bytes>"

    @property
    def stats(self) -> TlogStats:
        c = self._counters
        return TlogStats(
            bytes_read=self._bytes_read,
            records=int(c[fr.C_RECORDS]),
            unknown_id=int(c[fr.C_UNKNOWN_ID]),
            bad_crc=int(c[fr.C_BAD_CRC]),
            garbage_bytes=int(c[fr.C_GARBAGE_BYTES]),
            resyncs=int(c[fr.C_RESYNCS]),
            truncated=int(c[fr.C_TRUNCATED]),
            truncated_bytes=int(c[fr.C_TRUNCATED_BYTES]),
            signed=int(c[fr.C_SIGNED]),
            decode_errors=self._decode_errors,
            repaired_times=int(self._times[tj.S_REPAIRED]),
            empty=self._empty,
        )

    # -- reading -------------------------------------------------------------------

    def _reads(self) -> Iterator[bytes]:
        src = self._source
        if isinstance(src, bytes | bytearray | memoryview):
            yield bytes(src)
            return
        if isinstance(src, str | os.PathLike):
            try:
                handle = Path(src).open("rb")  # noqa: SIM115 - closed by the with below
            except FileNotFoundError:
                raise TlogError(f"{os.fspath(src)}: no such file") from None
            except IsADirectoryError:
                raise TlogError(f"{os.fspath(src)}: is a directory, not a tlog") from None
            except OSError as exc:
                raise TlogError(f"{os.fspath(src)}: cannot open: {exc.strerror}") from None
            with handle:
                yield from _read_all(handle, self._chunk_size)
            return
        yield from _read_all(src, self._chunk_size)

    def chunks(self) -> Iterator[TlogChunk]:
        """Split the whole source, one :class:`TlogChunk` per buffer read, its times
        judged (a chunk is held until the next is split: its last times need followers)."""
        lo, hi = self._plausible_us
        pending: TlogChunk | None = None
        for chunk in self._split():
            if pending is None:
                tj.seed(self._times, chunk.timestamps_us, lo, hi)
            else:
                ahead = chunk.timestamps_us[: tj.LOOKAHEAD].copy()
                tj.judge(pending.timestamps_us, ahead, pending.flags, self._times, lo, hi,
                         tj.JUMP_US)  # fmt: skip
                yield pending
            pending = chunk
        if pending is not None:
            tj.judge(pending.timestamps_us, np.zeros(0, np.int64), pending.flags, self._times,
                     lo, hi, tj.JUMP_US)  # fmt: skip
            yield pending

    def _split(self) -> Iterator[TlogChunk]:
        self._counters[:] = 0
        self._bytes_read = 0
        self._decode_errors = 0
        self._empty = False
        self._times = tj.new_state()
        state = np.array([-1, 0], np.int64)
        carry = b""
        offset = 0  # of carry[0] in the source
        reads = self._reads()
        while True:
            data = next(reads, None)
            final = data is None
            if data:
                self._bytes_read += len(data)
            buf = carry + data if data else carry
            if final and not buf:
                self._empty = self._bytes_read == 0
                return
            arr = np.frombuffer(buf, np.uint8)
            i64, i32, u8 = fr.new_outputs(len(buf))
            pos, k = fr.split_records(
                arr, 0, final, self.dialect.table, state, self._counters, i64, i32, u8
            )
            if k:
                yield TlogChunk(
                    data=buf,
                    offset=offset,
                    starts=i64[:k, fr.O_START],
                    timestamps_us=i64[:k, fr.O_TIMESTAMP],
                    lengths=i32[:k, fr.O_LENGTH],
                    msgids=i32[:k, fr.O_MSGID],
                    flags=u8[:k, fr.O_FLAGS],
                    sysids=u8[:k, fr.O_SYSID],
                    compids=u8[:k, fr.O_COMPID],
                    seqs=u8[:k, fr.O_SEQ],
                )
            if final:
                return
            carry = buf[pos:]
            offset += pos

    def __iter__(self) -> Iterator[TlogRecord]:
        for _, rec in self.located():
            yield rec

    def located(self) -> Iterator[tuple[int, TlogRecord]]:
        """Every record with its byte offset in the source (where refused.py's marks point)."""
        decode_all = self._decode_all
        wanted = self._wanted
        for chunk in self.chunks():
            data = chunk.data
            for start, length, msgid, ts in zip(
                chunk.starts.tolist(),
                chunk.lengths.tolist(),
                chunk.msgids.tolist(),
                chunk.timestamps_us.tolist(),
                strict=True,
            ):
                packet = data[start + 8 : start + 8 + length]
                msg = None
                if decode_all or msgid in wanted:
                    msg = self._decode(msgid, packet)
                yield chunk.offset + start, TlogRecord(ts, packet, msg)

    def messages(self, types: Iterable[str]) -> Iterator[TlogRecord]:
        """Only the records of ``types``, decoded; every other CRC is still checked."""
        for _, records in self.scan(types):
            yield from records

    def scan(self, types: Iterable[str]) -> Iterator[tuple[TlogChunk, list[TlogRecord]]]:
        """Each chunk's arrays with its records of ``types`` decoded: one pass serves
        both vectorised statistics over every record and a look at a few types."""
        ids = np.array(sorted(self.dialect.ids_of(list(types))), np.int32)
        for chunk in self.chunks():
            data = chunk.data
            rows = np.flatnonzero(np.isin(chunk.msgids, ids))
            records = []
            for start, length, msgid, ts in zip(
                chunk.starts[rows].tolist(),
                chunk.lengths[rows].tolist(),
                chunk.msgids[rows].tolist(),
                chunk.timestamps_us[rows].tolist(),
                strict=True,
            ):
                packet = data[start + 8 : start + 8 + length]
                records.append(TlogRecord(ts, packet, self._decode(msgid, packet)))
            yield chunk, records

    def _decode(self, msgid: int, packet: bytes) -> Any:
        try:
            decoder = self._decoders[msgid]
        except KeyError:
            decoder = self._decoders[msgid] = self.dialect.decoder(msgid)
        if decoder is None:
            return None
        try:
            return decoder(packet)
        except Exception as exc:  # a content problem: counted, never raised
            self._decode_errors += 1
            log.debug("%s: cannot decode msgid %d: %s", self.name, msgid, exc)
            return None


def _read_all(handle: IO[bytes], chunk_size: int) -> Iterator[bytes]:
    while True:
        try:
            data = handle.read(chunk_size)
        except OSError as exc:
            raise TlogError(f"{getattr(handle, 'name', '<stream>')}: read failed: {exc}") from None
        if not data:
            return
        yield bytes(data)


def read_tlog(
    source: Source, *, decode: DecodeSpec = (), dialect: str = "ardupilotmega"
) -> Iterator[TlogRecord]:
    """Shorthand for ``iter(TlogReader(source, decode=..., dialect=...))``."""
    return iter(TlogReader(source, decode=decode, dialect=dialect))
