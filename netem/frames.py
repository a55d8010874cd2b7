"""The MAVLink a datagram carries, read just enough to place its sender (sans-I/O).

A vehicle's datagram holds one or more MAVLink 1 (0xFE) or 2 (0xFD) frames back to back
(PX4 and vehicle_sim bundle a tick's frames up to the MTU). The emulator needs four
things from them, and decodes nothing else:

* the system id (from every frame's header),
* ``GLOBAL_POSITION_INT`` (33): lat, lon (1e-7 degrees) and alt (mm AMSL) at payload
  offsets 4, 8 and 12,
* ``HOME_POSITION`` (242): latitude, longitude, altitude at offsets 0, 4 and 8 (to anchor
  a mission frame that has no geodetic origin),
* ``HEARTBEAT`` (0): the vehicle type at offset 4 and the armed flag (``base_mode`` bit
  7, MAV_MODE_FLAG_SAFETY_ARMED) at offset 6: a vehicle whose flight is over (armed
  once, disarmed now: landed, or fallen after a kill) relays nobody.

Those three are trusted only when their CRC (X.25 with the message's CRC_EXTRA, 104 for
the positions, 50 for HEARTBEAT) checks; MAVLink 2 trims trailing zero bytes of a
payload, so a short payload is padded back with zeros before it is read. Bytes that are
not a frame are skipped up to the next magic byte; a frame cut short ends the walk.
Nothing here raises on input.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEARTBEAT = 0
GLOBAL_POSITION_INT = 33
HOME_POSITION = 242
_CRC_EXTRA = {HEARTBEAT: 50, GLOBAL_POSITION_INT: 104, HOME_POSITION: 104}
_PAYLOAD_LEN = {HEARTBEAT: 9, GLOBAL_POSITION_INT: 28, HOME_POSITION: 60}  # extensions included
_OFFSET = {GLOBAL_POSITION_INT: 4, HOME_POSITION: 0}
_ARMED = 0x80  # MAV_MODE_FLAG_SAFETY_ARMED
MAV_TYPE_GCS = 6
_LAT_LON_ALT = struct.Struct("<iii")
_SIGNED = 0x01  # MAVLink 2 incompat flag: a 13-byte signature follows the CRC


def _crc_table() -> tuple[int, ...]:
    table = []
    for index in range(256):  # index = (crc ^ byte) & 0xFF of the bitwise algorithm
        tmp = (index ^ (index << 4)) & 0xFF
        table.append(((tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF)
    return tuple(table)


_TABLE = _crc_table()


def x25(data: bytes | memoryview, extra: int) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX) of ``data`` followed by the CRC_EXTRA byte."""
    crc = 0xFFFF
    for byte in (*data, extra):
        crc = (crc >> 8) ^ _TABLE[(crc ^ byte) & 0xFF]
    return crc


@dataclass(frozen=True, slots=True)
class Frame:
    start: int  # offset of the magic byte in the datagram
    header_len: int  # 6 (v1) or 10 (v2)
    payload_len: int
    msgid: int
    sysid: int
    compid: int

    @property
    def crc_at(self) -> int:
        return self.start + self.header_len + self.payload_len


@dataclass(frozen=True, slots=True)
class Fix:
    """A position a vehicle reported: where it is, or (``home``) where its home is."""

    sysid: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    home: bool


@dataclass(frozen=True, slots=True)
class Beat:
    """A vehicle's HEARTBEAT: who it is and whether its motors are armed."""

    sysid: int
    armed: bool


def frames(data: bytes) -> Iterator[Frame]:
    """Every complete frame in ``data``, in order (CRC not checked: see :func:`fixes`)."""
    n = len(data)
    i = 0
    while i < n:
        magic = data[i]
        if magic == MAGIC_V2 and i + 10 <= n:
            length = data[i + 1]
            total = 10 + length + 2 + (13 if data[i + 2] & _SIGNED else 0)
            if i + total > n:
                return
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            yield Frame(i, 10, length, msgid, data[i + 5], data[i + 6])
            i += total
        elif magic == MAGIC_V1 and i + 6 <= n:
            length = data[i + 1]
            total = 6 + length + 2
            if i + total > n:
                return
            yield Frame(i, 6, length, data[i + 5], data[i + 3], data[i + 4])
            i += total
        elif magic in (MAGIC_V1, MAGIC_V2):
            return  # a header cut short
        else:
            nxt = [j for j in (data.find(b"\xfd", i + 1), data.find(b"\xfe", i + 1)) if j >= 0]
            if not nxt:
                return
            i = min(nxt)


def fixes(data: bytes) -> list[Fix]:
    """The CRC-checked positions and homes in ``data``."""
    return [r for r in read(data) if isinstance(r, Fix)]


def read(data: bytes) -> list[Fix | Beat]:
    """The CRC-checked positions, homes and vehicle HEARTBEATs in ``data``, in order."""
    out: list[Fix | Beat] = []
    view = memoryview(data)
    for f in frames(data):
        extra = _CRC_EXTRA.get(f.msgid)
        if extra is None or f.payload_len > _PAYLOAD_LEN[f.msgid]:
            continue
        crc = data[f.crc_at] | data[f.crc_at + 1] << 8
        if x25(view[f.start + 1 : f.crc_at], extra) != crc:
            continue
        payload = bytes(view[f.start + f.header_len : f.crc_at])
        payload += bytes(_PAYLOAD_LEN[f.msgid] - len(payload))  # MAVLink 2 trims zeros
        if f.msgid == HEARTBEAT:
            if payload[4] != MAV_TYPE_GCS:  # a ground station's beat says nothing of a vehicle
                out.append(Beat(f.sysid, bool(payload[6] & _ARMED)))
            continue
        lat, lon, alt = _LAT_LON_ALT.unpack_from(payload, _OFFSET[f.msgid])
        home = f.msgid == HOME_POSITION
        out.append(Fix(f.sysid, lat * 1e-7, lon * 1e-7, alt * 1e-3, home))
    return out
