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
from dataclasses import dataclass

from ground_station.links.wire import spans

HEARTBEAT = 0
GLOBAL_POSITION_INT = 33
HOME_POSITION = 242
_CRC_EXTRA = {HEARTBEAT: 50, GLOBAL_POSITION_INT: 104, HOME_POSITION: 104}
_PAYLOAD_LEN = {HEARTBEAT: 9, GLOBAL_POSITION_INT: 28, HOME_POSITION: 60}  # extensions included
_OFFSET = {GLOBAL_POSITION_INT: 4, HOME_POSITION: 0}
_ARMED = 0x80  # MAV_MODE_FLAG_SAFETY_ARMED
MAV_TYPE_GCS = 6
_LAT_LON_ALT = struct.Struct("<iii")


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


def fixes(data: bytes) -> list[Fix]:
    """The CRC-checked positions and homes in ``data``."""
    return [r for r in read(data) if isinstance(r, Fix)]


def read(data: bytes) -> list[Fix | Beat]:
    """The CRC-checked positions, homes and vehicle HEARTBEATs in ``data``, in order."""
    out: list[Fix | Beat] = []
    view = memoryview(data)
    for f in spans(data):  # the frame walk is ground_station.links.wire's
        extra = _CRC_EXTRA.get(f.msgid)
        if extra is None or f.payload_len > _PAYLOAD_LEN[f.msgid]:
            continue
        if not f.crc_ok(view, extra):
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
