"""GPS noise on a seeded virtual clock: statistics, determinism, and what the vehicle reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.simkit import GROUND_M, ORIGIN, Sim
from test_mavlink_face import Gcs

from planner.geo import LocalFrame
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.cli import config_from_args
from vehicle_sim.errors import SimConfigError
from vehicle_sim.flavours import ARDUPILOT, PX4
from vehicle_sim.fleet import build_world, make_vehicle
from vehicle_sim.gps import GpsError, GpsNoiseParams, initial_error, step_error
from vehicle_sim.mavlink_face import MavlinkFace
from vehicle_sim.world import FlatGround


def walk(params: GpsNoiseParams, seed: int, steps: int, dt_s: float) -> np.ndarray:
    """(steps, 6): walk e/n/u and raw e/n/u after every step."""
    rng = np.random.default_rng(seed)
    err = initial_error(params, rng)
    out = np.empty((steps, 6))
    for k in range(steps):
        err = step_error(err, params, dt_s, rng)
        out[k] = (err.walk_e_m, err.walk_n_m, err.walk_u_m, err.raw_e_m, err.raw_n_m,
                  err.raw_u_m)  # fmt: skip
    return out


def test_the_raw_error_has_the_sigma_asked_for_and_wanders_slowly() -> None:
    params = GpsNoiseParams(sigma_h_m=1.5, tau_s=60.0)
    e = walk(params, seed=1, steps=40_000, dt_s=1.0)  # 11 hours: ~330 correlation times
    assert np.std(e[:, 3]) == pytest.approx(1.5, rel=0.12)
    assert np.std(e[:, 4]) == pytest.approx(1.5, rel=0.12)
    assert np.std(e[:, 5]) == pytest.approx(1.5 * 1.45, rel=0.12)  # VDOP = 1.45 HDOP
    assert abs(np.mean(e[:, 3])) < 0.3  # no bias
    # the walk is correlated over tau (exp(-1) after 60 s), the white part is not
    w = e[:, 0] - e[:, 0].mean()
    lag = 60
    rho = float(np.dot(w[:-lag], w[lag:]) / np.dot(w, w))
    assert rho == pytest.approx(math.exp(-1), abs=0.12)
    white = e[:, 3] - e[:, 0]
    assert np.std(white) == pytest.approx(0.3 * 1.5, rel=0.05)
    assert abs(float(np.corrcoef(white[:-1], white[1:])[0, 1])) < 0.03


def test_the_statistics_do_not_depend_on_the_step() -> None:
    params = GpsNoiseParams(sigma_h_m=2.0, tau_s=20.0)
    coarse = walk(params, seed=2, steps=20_000, dt_s=1.0)
    fine = walk(params, seed=3, steps=20_000, dt_s=0.05)[::20]  # same 1 s samples, 20 steps each
    for e in (coarse, fine):
        assert np.std(e[:, 0]) == pytest.approx(params.walk_sigma_h_m, rel=0.15)
    assert params.walk_sigma_h_m**2 + params.white_sigma_h_m**2 == pytest.approx(4.0)


def test_same_seed_same_errors_other_seed_other_errors() -> None:
    params = GpsNoiseParams()
    assert np.array_equal(walk(params, 7, 500, 0.05), walk(params, 7, 500, 0.05))
    assert not np.array_equal(walk(params, 7, 500, 0.05), walk(params, 8, 500, 0.05))


def test_a_zero_step_changes_nothing() -> None:
    err = GpsError(1.0, 2.0, 3.0, 1.5, 2.5, 3.5)
    assert step_error(err, GpsNoiseParams(), 0.0, np.random.default_rng(0)) is err


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"sigma_h_m": 0.0}, "sigma_h_m"), ({"sigma_h_m": math.nan}, "sigma_h_m"),
     ({"tau_s": -1.0}, "tau_s"), ({"white_fraction": 1.0}, "white_fraction")],
)  # fmt: skip
def test_bad_parameters_are_refused_by_name(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        GpsNoiseParams(**kwargs)


def vehicle(flavour=ARDUPILOT, noise: GpsNoiseParams | None = None, seed: int = 0) -> Sim:
    ap = Autopilot(1, flavour, x_m=0.0, y_m=0.0, ground=FlatGround(GROUND_M),
                   frame=LocalFrame(ORIGIN), gps_noise=noise,
                   rng=np.random.default_rng(seed))  # fmt: skip
    return Sim(ap)


def reports(sim: Sim, seconds: float) -> list[tuple[object, object, object, object]]:
    """(GPS_RAW_INT, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, true state) every 0.5 s."""
    face = MavlinkFace(sim.ap, rates_hz={24: 4.0, 33: 4.0, 32: 4.0})  # due at every look
    gcs = Gcs()
    out = []
    for _ in range(round(seconds / 0.5)):
        sim.run(0.5)
        by = {m.get_type(): m for m in gcs.decode(face.tick(sim.t_s, 0.0))}
        out.append((by["GPS_RAW_INT"], by["GLOBAL_POSITION_INT"], by["LOCAL_POSITION_NED"],
                    sim.ap.state))  # fmt: skip
    return out


def offsets_m(msg_lat: int, msg_lon: int) -> tuple[float, float]:
    """East, north metres of a 1e-7 degree position from the vehicle's (fixed) home."""
    frame = LocalFrame(ORIGIN)
    x, y, _ = frame.to_mission(msg_lat * 1e-7, msg_lon * 1e-7, 0.0)
    return x, y


def test_noise_is_off_by_default_and_fixes_are_exact() -> None:
    for raw, gpi, lpn, st in reports(vehicle(PX4), 5.0):
        assert (raw.eph, raw.epv, raw.h_acc) == (80, 120, 500)
        assert (raw.lat, raw.lon) == (gpi.lat, gpi.lon)
        assert offsets_m(gpi.lat, gpi.lon) == pytest.approx((st.x_m, st.y_m), abs=0.02)
        assert (lpn.x, lpn.y) == (pytest.approx(0.0, abs=1e-6), pytest.approx(0.0, abs=1e-6))


def test_noisy_fixes_carry_their_hdop_and_the_estimate_carries_the_walk() -> None:
    noise = GpsNoiseParams(sigma_h_m=1.5)
    sim = vehicle(noise=noise, seed=11)
    rows = reports(sim, 120.0)
    raw_dev, est_dev = [], []
    for raw, gpi, lpn, st in rows:
        assert (raw.eph, raw.epv) == (75, 109)  # HDOP 0.75, VDOP 1.09
        assert (raw.h_acc, raw.v_acc) == (1500, 2175)
        assert raw.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
        e_raw, n_raw = offsets_m(raw.lat, raw.lon)
        e_est, n_est = offsets_m(gpi.lat, gpi.lon)
        raw_dev.append((e_raw - st.x_m, n_raw - st.y_m))
        est_dev.append((e_est - st.x_m, n_est - st.y_m))
        # LOCAL_POSITION_NED is the same estimate (north, east from the boot origin)
        assert (lpn.y, lpn.x) == (pytest.approx(e_est, abs=0.05), pytest.approx(n_est, abs=0.05))
        assert gpi.alt == round(GROUND_M * 1000)  # barometric altitude: no GPS error
    raw_dev_m, est_dev_m = np.array(raw_dev), np.array(est_dev)
    assert np.abs(raw_dev_m).max() > 0.3  # there is an error, and it is bounded
    assert np.abs(raw_dev_m).max() < 6 * 1.5
    # raw = estimate + white noise: fast scatter around the slowly moving estimate
    white = raw_dev_m - est_dev_m
    assert np.std(white) == pytest.approx(0.3 * 1.5, rel=0.3)
    assert np.std(np.diff(est_dev_m[:, 0])) < np.std(np.diff(raw_dev_m[:, 0]))
    # the vehicle itself does not move: the noise is in what it reports
    assert sim.ap.state.x_m == 0.0


def test_noisy_runs_repeat_with_a_seed() -> None:
    noise = GpsNoiseParams()

    def lats(seed: int) -> list[int]:
        return [raw.lat for raw, _, _, _ in reports(vehicle(noise=noise, seed=seed), 10.0)]

    assert lats(5) == lats(5)
    assert lats(5) != lats(6)


def test_cli_option() -> None:
    assert config_from_args(["--count", "1", "--gps-noise", "2.5"]).gps_noise_m == 2.5
    assert config_from_args(["--count", "1"]).gps_noise_m == 0.0
    with pytest.raises(SimConfigError, match=r"--gps-noise: must be 0\.\.100 m, got -1"):
        config_from_args(["--count", "1", "--gps-noise", "-1"])


def test_the_fleet_gives_each_vehicle_its_own_seeded_noise() -> None:
    cfg = config_from_args(["--count", "2", "--gps-noise", "1.5", "--seed", "3"])
    world = build_world(cfg)
    (a, _), (b, _) = make_vehicle(cfg, world, 1), make_vehicle(cfg, world, 2)
    (a2, _) = make_vehicle(cfg, world, 1)
    assert a.gps_noise == GpsNoiseParams(1.5)
    assert a.gps_error == a2.gps_error  # same seed and system id: same stream
    assert a.gps_error != b.gps_error
