"""Network emulator: the relay chain's multihop radio between the ground station and the fleet.

A UDP forwarder that delivers a packet to or from UAV k only while the mission's link
model (``planner.link_model``: range, line of sight, loss, latency) has a route from the
base station to k, judged on the positions the vehicles themselves report.

Run it as a process (``python -m netem MISSION --count N ...``) or in
process::

    config = NetemConfig(mission, count, vehicles=parse_endpoint("udpin://127.0.0.1:P"),
                         gcs=parse_endpoint("udpout://127.0.0.1:G"), speedup=S)
    async with Emulator(config) as emulator:
        ...                       # the fleet and the ground station talk through it
        counters = emulator.snapshot()
"""

from netem.forwarder import Emulator, NetemConfig
from netem.frames import Fix, fixes
from netem.network import Direction, Network, Outcome, Verdict, origin_at_base

__all__ = [
    "Direction",
    "Emulator",
    "Fix",
    "NetemConfig",
    "Network",
    "Outcome",
    "Verdict",
    "fixes",
    "origin_at_base",
]
