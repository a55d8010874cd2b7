"""One virtual clock for the fleet, the network emulator and the ground station.

``skyrelay sil`` runs every participant in lockstep by default: simulated time advances a
tick (``tick_s``, 40 ms) only when every process has finished the previous one and has
been handed every MAVLink datagram sent to it before it. The MAVLink stays real (MAVLink 2
bytes over UDP between the same processes); beside it runs this clock protocol, over one
TCP connection per member to the coordinator, which the fleet hosts
(``skyrelay sim --lockstep-port P``; the others join with ``--lockstep HOST:P``).

* ``coordinator`` -- the protocol's rules, sans-I/O;
* ``loop`` -- ``LockstepLoop``, the asyncio loop whose clock is the virtual one;
* ``participant`` -- a member's side: its MAVLink sockets counted and handed over tick by
  tick (``open_udp``);
* ``host`` -- the coordinator served over TCP, with the wall-clock ceiling.
"""

from skyrelay.lockstep.coordinator import PROTOCOL_VERSION, Coordinator, ProtocolError
from skyrelay.lockstep.host import ClockHost, HostSettings
from skyrelay.lockstep.loop import (
    LockstepLoop,
    call_later_wall,
    new_loop,
    run_on_virtual_time,
    wall_sleep,
)
from skyrelay.lockstep.participant import LockstepError, ManagedTransport, Participant, open_udp

DEFAULT_TICK_S = 0.04  # 25 Hz: the executor's 12.5 Hz is every second tick

__all__ = [
    "DEFAULT_TICK_S",
    "PROTOCOL_VERSION",
    "ClockHost",
    "Coordinator",
    "HostSettings",
    "LockstepError",
    "LockstepLoop",
    "ManagedTransport",
    "Participant",
    "ProtocolError",
    "call_later_wall",
    "new_loop",
    "open_udp",
    "run_on_virtual_time",
    "wall_sleep",
]
