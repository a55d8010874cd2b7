"""A MAVLink dialect as the tlog reader needs it: CRC_EXTRA table and fast decoders.

Decoders build the same pymavlink message objects as ``MAVLink.decode`` (so code written
against pymavlink's types works on them) but skip its second CRC pass: the frame
splitter has already checked every CRC.
"""

from __future__ import annotations

import importlib
import operator
import re
import struct
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from functools import cache
from types import ModuleType
from typing import Any

import numpy as np

from ground_station.tlog.errors import TlogError
from ground_station.tlog.framing import HEADER_V1, HEADER_V2, SIGNATURE_LEN, Int16Array, crc_table

Decoder = Callable[[bytes], Any]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


@dataclass(frozen=True, slots=True, eq=False)
class Dialect:
    """One pymavlink v2.0 dialect module (which parses MAVLink 1 frames as well)."""

    name: str
    module: ModuleType = field(repr=False)
    table: Int16Array = field(repr=False)
    ids_by_name: dict[str, int] = field(repr=False)
    names_by_id: dict[int, str] = field(repr=False)

    def ids_of(self, names: Collection[str]) -> frozenset[int]:
        """Message names (e.g. "GLOBAL_POSITION_INT") -> ids; unknown names are an error."""
        unknown = sorted(n for n in names if n.upper() not in self.ids_by_name)
        if unknown:
            raise TlogError(
                f"dialect {self.name!r} has no message type {', '.join(unknown)} "
                "(names are upper case, e.g. GLOBAL_POSITION_INT)"
            )
        return frozenset(self.ids_by_name[n.upper()] for n in names)

    def type_name(self, msgid: int) -> str:
        """pymavlink's get_type() for a msgid, ``UNKNOWN_<id>`` when not in the dialect."""
        return self.names_by_id.get(msgid, f"UNKNOWN_{msgid}")

    def decoder(self, msgid: int) -> Decoder | None:
        return _decoder(self.name, msgid)


@cache
def load_dialect(name: str = "ardupilotmega") -> Dialect:
    """Load ``pymavlink.dialects.v20.<name>``; a bad name is a TlogError naming it."""
    if not _NAME.match(name):
        raise TlogError(f"dialect name {name!r} is not a valid module name")
    try:
        module = importlib.import_module(f"pymavlink.dialects.v20.{name}")
    except ImportError:
        raise TlogError(
            f"unknown MAVLink dialect {name!r} (pymavlink has e.g. ardupilotmega, common, "
            "development, all)"
        ) from None
    mavlink_map: dict[int, Any] = module.mavlink_map
    return Dialect(
        name=name,
        module=module,
        table=crc_table({k: int(v.crc_extra) for k, v in mavlink_map.items()}),
        ids_by_name={cls.msgname: msgid for msgid, cls in mavlink_map.items()},
        names_by_id={msgid: cls.msgname for msgid, cls in mavlink_map.items()},
    )


@cache
def _decoder(dialect_name: str, msgid: int) -> Decoder | None:
    module = load_dialect(dialect_name).module
    cls = module.mavlink_map.get(msgid)
    if cls is None:
        return None
    unpacker: struct.Struct = cls.unpacker
    size = unpacker.size
    orders: list[int] = list(cls.orders)
    lengths: list[int] = list(cls.lengths)
    header_cls = module.MAVLink_header
    init = cls.__init__
    new = cls.__new__
    if sum(lengths) == len(lengths):
        reorder: Callable[[tuple[Any, ...]], Any]
        if orders == list(range(len(orders))):
            reorder = list
        elif len(orders) == 1:
            only = orders[0]

            def reorder(t: tuple[Any, ...]) -> list[Any]:
                return [t[only]]
        else:
            getter = operator.itemgetter(*orders)

            def reorder(t: tuple[Any, ...]) -> list[Any]:
                return list(getter(t))
    else:
        starts = [sum(lengths[:o]) for o in orders]
        spans = [(s, lengths[o]) for s, o in zip(starts, orders, strict=True)]

        def reorder(t: tuple[Any, ...]) -> list[Any]:
            out: list[Any] = []
            for s, n in spans:
                value = t[s]
                out.append(value if n == 1 or isinstance(value, bytes) else list(t[s : s + n]))
            return out

    has_bytes = any(ft == "char" or ft.startswith("char") for ft in cls.fieldtypes)

    def decode(packet: bytes) -> Any:
        if packet[0] == 0xFE:
            hlen = HEADER_V1
            mlen, seq, sysid, compid = packet[1], packet[2], packet[3], packet[4]
            incompat = compat = 0
            sig = 0
        else:
            hlen = HEADER_V2
            mlen, incompat, compat = packet[1], packet[2], packet[3]
            seq, sysid, compid = packet[4], packet[5], packet[6]
            sig = SIGNATURE_LEN if incompat & 1 else 0
        payload = packet[hlen : hlen + mlen]
        if mlen < size:
            payload += bytes(size - mlen)  # MAVLink 2 trims trailing zeros
        fields = reorder(unpacker.unpack(payload[:size]))
        if has_bytes:
            fields = [f.rstrip(b"\x00") if isinstance(f, bytes) else f for f in fields]
        msg = new(cls)
        init(msg, *fields)
        end = len(packet) - sig
        msg._msgbuf = bytearray(packet)
        msg._payload = packet[6 : end - 2]  # as pymavlink does (sic: 6 for both versions)
        msg._crc = packet[end - 2] | (packet[end - 1] << 8)
        msg._header = header_cls(msgid, incompat, compat, mlen, seq, sysid, compid)
        if sig:
            msg._signed = False  # not verified: we hold no key
            msg._link_id = packet[-13]
        return msg

    return decode


def type_names(dialect: Dialect, msgids: np.ndarray[Any, Any]) -> list[str]:
    return [dialect.type_name(int(m)) for m in msgids]
