"""A third simulated firmware, for tests only: a generic MAVLink autopilot
(MAV_AUTOPILOT_GENERIC) that flies as ArduCopter does but numbers its modes its own way
and sends integer parameters bytewise.

It shows what adding a firmware takes on the simulator's side: this module and its
``register`` line. ``python -m support.generic_sim ARGS`` is ``skyrelay sim ARGS`` with
it registered (``--flavor generic``).
"""

from __future__ import annotations

import sys
from dataclasses import replace

from vehicle_sim.firmware.ardupilot import ARDUPILOT
from vehicle_sim.flavour import Mode
from vehicle_sim.flavours import register

MAV_AUTOPILOT_GENERIC = 0
MODE_NUMBERS = {
    Mode.STABILIZE: 0,
    Mode.HOLD: 1,
    Mode.GUIDED: 2,
    Mode.LAND: 3,
    Mode.RTL: 4,
    Mode.MISSION: 5,
    Mode.ALTCTL: 6,
    Mode.POSCTL: 7,
    Mode.BRAKE: 8,
}

# integer parameters travel bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), as
# MAVSDK expects of any autopilot that is not ArduPilot
GENERIC = replace(
    ARDUPILOT,
    name="generic",
    autopilot=MAV_AUTOPILOT_GENERIC,
    modes=MODE_NUMBERS,
    param_bytewise=True,
)
register(GENERIC)

if __name__ == "__main__":
    from vehicle_sim.cli import main

    sys.exit(main(sys.argv[1:]))
