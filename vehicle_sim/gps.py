"""GPS position error: a seeded random walk plus white noise, pure (randomness injected).

The error of a GPS fix is mostly slow (satellite geometry, ionosphere, multipath drift
over tens of seconds) with a little fast noise on top. Each axis is modelled as

    b[k+1] = a * b[k] + sigma_b * sqrt(1 - a**2) * w[k],   a = exp(-dt / tau)
    e[k]   = b[k] + sigma_w * v[k],                          w, v ~ N(0, 1)

a first-order Gauss-Markov random walk ``b`` (stationary standard deviation ``sigma_b``,
correlation time ``tau``), discretised exactly so that its statistics do not depend on
the step (the same at any ``--speedup``), plus white noise ``sigma_w``. The parts are
split so that the raw fix's error has the standard deviation asked for:
``sigma_b**2 + sigma_w**2 = sigma_h**2``.

HDOP follows from ``sigma_h = HDOP * UERE`` with a user-equivalent range error of 2 m,
so the default 1.5 m reads HDOP 0.75, where the real u-blox fixes of the ArduCopter
flights in ../shared/data/tlogs sat (GPS_RAW_INT eph 67 to 82). VDOP is 1.45 HDOP (the
same logs' epv / eph). GPS_RAW_INT carries the raw error (walk and white noise);
GLOBAL_POSITION_INT and LOCAL_POSITION_NED, an autopilot's filtered estimate, carry the
walk only, and keep the true altitude (barometric, not GPS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

UERE_M = 2.0  # user-equivalent range error of a single-frequency receiver, 1 sigma
VDOP_PER_HDOP = 1.45


@dataclass(frozen=True, slots=True)
class GpsNoiseParams:
    """How noisy fixes are: ``sigma_h_m`` is the raw 1-sigma error per horizontal axis."""

    sigma_h_m: float = 1.5
    tau_s: float = 60.0  # correlation time of the random walk
    white_fraction: float = 0.3  # share of sigma_h_m that is white noise

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_h_m) and 0 < self.sigma_h_m <= 100):
            raise ValueError(f"sigma_h_m must be in (0, 100] m, got {self.sigma_h_m}")
        if not (math.isfinite(self.tau_s) and self.tau_s > 0):
            raise ValueError(f"tau_s must be a positive number, got {self.tau_s}")
        if not 0 <= self.white_fraction < 1:
            raise ValueError(f"white_fraction must be in [0, 1), got {self.white_fraction}")

    @property
    def hdop(self) -> float:
        return self.sigma_h_m / UERE_M

    @property
    def vdop(self) -> float:
        return self.hdop * VDOP_PER_HDOP

    @property
    def sigma_v_m(self) -> float:
        return self.vdop * UERE_M

    @property
    def white_sigma_h_m(self) -> float:
        return self.white_fraction * self.sigma_h_m

    @property
    def walk_sigma_h_m(self) -> float:
        return math.sqrt(self.sigma_h_m**2 - self.white_sigma_h_m**2)


@dataclass(frozen=True, slots=True)
class GpsError:
    """The current error (metres east, north, up): ``walk_*`` the slow part, ``raw_*``
    what the latest fix is off by (walk plus white noise)."""

    walk_e_m: float = 0.0
    walk_n_m: float = 0.0
    walk_u_m: float = 0.0
    raw_e_m: float = 0.0
    raw_n_m: float = 0.0
    raw_u_m: float = 0.0


NO_ERROR = GpsError()


def initial_error(params: GpsNoiseParams, rng: np.random.Generator) -> GpsError:
    """An error drawn from the stationary distribution (a receiver that has been on)."""
    z = rng.standard_normal(6)
    sh, sv = _walk_sigmas(params)
    return _add_white((sh * z[0], sh * z[1], sv * z[2]), z[3:], params)


def step_error(
    error: GpsError, params: GpsNoiseParams, dt_s: float, rng: np.random.Generator
) -> GpsError:
    """The error ``dt_s`` simulated seconds later (exact Gauss-Markov discretisation)."""
    if dt_s <= 0:
        return error
    a = math.exp(-dt_s / params.tau_s)
    kick = math.sqrt(1.0 - a * a)
    z = rng.standard_normal(6)
    sh, sv = _walk_sigmas(params)
    walk = (
        a * error.walk_e_m + sh * kick * z[0],
        a * error.walk_n_m + sh * kick * z[1],
        a * error.walk_u_m + sv * kick * z[2],
    )
    return _add_white(walk, z[3:], params)


def _walk_sigmas(params: GpsNoiseParams) -> tuple[float, float]:
    """Stationary sigma of the walk, horizontal and vertical."""
    return params.walk_sigma_h_m, params.walk_sigma_h_m * VDOP_PER_HDOP


def _add_white(walk: tuple[float, float, float], z: np.ndarray, params: GpsNoiseParams) -> GpsError:
    we, wn, wu = (float(v) for v in walk)
    white_h = params.white_sigma_h_m
    white_v = white_h * VDOP_PER_HDOP
    return GpsError(
        we, wn, wu,
        we + white_h * float(z[0]), wn + white_h * float(z[1]), wu + white_v * float(z[2]),
    )  # fmt: skip
