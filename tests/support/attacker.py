"""A third party on the ground station's network, as a process of its own (issue 12's
attacks, from outside): ``python -m support.attacker --victim-port P --fleet-port Q
--sysid N --out FILE``.

From one UDP socket of its own, at 20 Hz of the wall clock until SIGTERM:

* *fake fleet*: HEARTBEATs of six system ids that are no vehicle of the mission (and one
  of the real ``--sysid`` on the other vehicle's endpoint ``--fleet-port``), from before
  the fleet starts;

and from SIGUSR1 on (the vehicles flying: an attacker who speaks before a vehicle is
heard at all takes its place without a key, which is what signing is for):

* *redirect*: HEARTBEATs claiming ``--sysid`` from component 2, to ``--victim-port``;
* *spoof*: HEARTBEAT and GLOBAL_POSITION_INT claiming ``--sysid`` component 1, far away
  (latitude 10) and in a mode number no vehicle uses.

Unsigned, as a stranger without the key would send. At the end it writes what it received
(message type -> count) as JSON to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import time
from collections import Counter
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

SPOOF_LAT_DEG = 10.0
SPOOF_MODE = 0x7F7F7F  # no firmware's custom mode
FAKE_SYSIDS = range(101, 107)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--victim-port", type=int, required=True)
    p.add_argument("--fleet-port", type=int, required=True)
    p.add_argument("--sysid", type=int, required=True)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    stop = attack = False

    def on_term(*_: object) -> None:
        nonlocal stop
        stop = True

    def on_usr1(*_: object) -> None:
        nonlocal attack
        attack = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGUSR1, on_usr1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    got: Counter[str] = Counter()
    as_camera = mavlink.MAVLink(None, srcSystem=a.sysid, srcComponent=2)
    as_autopilot = mavlink.MAVLink(None, srcSystem=a.sysid, srcComponent=1)
    fakes = [mavlink.MAVLink(None, srcSystem=s, srcComponent=1) for s in FAKE_SYSIDS]
    victim, fleet = ("127.0.0.1", a.victim_port), ("127.0.0.1", a.fleet_port)
    boot = time.monotonic()
    while not stop:
        hb = mavlink.MAVLink_heartbeat_message(2, 12, 0x81 | 0x80, SPOOF_MODE, 4, 3)
        for mav in fakes:
            sock.sendto(hb.pack(mav), fleet)
        sock.sendto(hb.pack(as_autopilot), fleet)  # a real id on another vehicle's endpoint
        if attack:
            sock.sendto(hb.pack(as_camera), victim)
            ms = int((time.monotonic() - boot) * 1000)
            pos = mavlink.MAVLink_global_position_int_message(
                ms, round(SPOOF_LAT_DEG * 1e7), 0, 500_000, 100_000, 0, 0, 0, 0
            )
            sock.sendto(hb.pack(as_autopilot) + pos.pack(as_autopilot), victim)
        deadline = time.monotonic() + 0.05
        while time.monotonic() < deadline:
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                time.sleep(0.005)
                continue
            got.update(m.get_type() for m in rx.parse_buffer(data) or [])
    a.out.write_text(json.dumps(dict(got)))


if __name__ == "__main__":
    main()
