"""100,000 random and mutated frames into a vehicle's MAVLink face: nothing escapes."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.fuzzkit import fuzz_frames
from support.simkit import make_sim

from vehicle_sim.flavours import ARDUPILOT, PX4
from vehicle_sim.mavlink_face import MavlinkFace

FRAMES = 100_000


def test_face_survives_100k_fuzzed_frames_then_still_acks() -> None:
    for flavour, seed in ((PX4, 1), (ARDUPILOT, 2)):
        sim = make_sim(flavour)
        face = MavlinkFace(sim.ap)
        t = 0.0
        for k, data in enumerate(fuzz_frames(seed, FRAMES // 2)):
            face.receive(data, t, t)
            if k % 50 == 0:  # the vehicle keeps flying meanwhile
                t += 0.05
                sim.ap.step(0.05, t)
                face.tick(t, t)
        stats = face.stats
        assert stats.handler_errors == 0, "a handler raised on some input"
        assert stats.bad_crc > 0
        assert stats.frames > 10_000
        st = sim.ap.state
        assert all(math.isfinite(v) for v in (st.x_m, st.y_m, st.z_m, st.used_mah))
        gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        rx = mavlink.MAVLink(None)
        rx.robust_parsing = True
        cmd = mavlink.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        replies = [m for f in face.receive(cmd.pack(gcs), t, t) for m in rx.parse_buffer(f) or []]
        acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1
        assert acks[0].result == mavlink.MAV_RESULT_ACCEPTED
