"""The radio link between two nodes (base station or UAV): can they talk, and how well.

The paper's model (the defaults of ``[radio]``) is pure range: nodes ``d`` metres apart
(3-D) talk iff ``d <= R_C`` (``uav.comm_range``), without loss or delay. Not in the paper,
each switched on in the mission's ``[radio]`` table:

* **range margin** (``range_margin_m``): the radio reaches ``R = R_C + margin``; the
  planner still keeps its links within R_C (below, R_C stands for R);
* **line of sight** (``line_of_sight``): the segment must clear the DEM and the obstacle
  cylinders (``planner.sight``, sampled every ``los_step_m`` or closer);
* **packet loss** (``model = "log_distance"``): log-distance path loss with log-normal
  fading. With path-loss exponent ``n`` the mean margin of a link of length ``d`` is
  ``M(d) = M_edge + 10 n log10(R_C / d)`` dB, ``M_edge`` (``edge_margin_db``) being what
  is left at R_C; a packet is lost when the fading, ``X ~ N(0, sigma^2)`` dB
  (``fading_sigma_db``), eats the margin, so ``p_loss(d) = P(X > M(d)) = Q(M(d) / sigma)``:
  0 at d = 0, rising towards R_C, where it is ``Q(M_edge / sigma)`` (23 % by default),
  and R_C remains a hard edge. The draws are the caller's (an injected Generator, one
  ``random()`` per hop and packet: :func:`delivered`);
* **latency** (``hop_latency_ms``): what each hop adds, in simulated time.

A link's *quality* is its delivery probability ``1 - p_loss`` (0 for no link); a route's
is the product over its hops (``planner.routing``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from planner.obstacles import Obstacles
from planner.params import RadioParams
from planner.sight import line_of_sight, obstacle_tops_m
from planner.terrain import Terrain

if TYPE_CHECKING:
    from planner.mission import Mission

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]


@dataclass(frozen=True, slots=True, eq=False)
class Links:
    """Per pair of nodes: how far apart, whether they can talk, and how well."""

    distance_m: FloatArray  # (n,) 3-D distance
    in_range: BoolArray  # (n,) distance <= R_C
    line_of_sight: BoolArray  # (n,) clear segment (all True when the model does not check)
    loss_probability: FloatArray  # (n,) per packet, on a usable link; 1 where there is none
    hop_latency_s: float  # simulated seconds each hop adds

    @property
    def usable(self) -> BoolArray:
        usable: BoolArray = self.in_range & self.line_of_sight
        return usable

    @property
    def quality(self) -> FloatArray:
        """Delivery probability per packet (0 where there is no link)."""
        quality: FloatArray = 1.0 - self.loss_probability
        return quality


def loss_probability(
    distance_m: npt.ArrayLike, comm_range_m: float, radio: RadioParams
) -> FloatArray:
    """Packet-loss probability at ``distance_m`` (within range; 1 beyond R_C)."""
    d = np.asarray(distance_m, dtype=np.float64)
    beyond = d > comm_range_m
    if radio.model == "range":
        return np.where(beyond, 1.0, 0.0)
    with np.errstate(divide="ignore"):
        margin_db = radio.edge_margin_db + 10.0 * radio.path_loss_exponent * np.log10(
            comm_range_m / d
        )
    p: FloatArray = np.where(beyond, 1.0, _normal_cdf(-margin_db / radio.fading_sigma_db))
    return p


# Phi(x) = erfc(-x / sqrt 2) / 2, from the standard library: scipy.special's ndtr is the
# same function for 0.1 s more start-up of every ``skyrelay plan`` (a few hops to rate)
_erfc = np.vectorize(math.erfc, otypes=[np.float64])


def _normal_cdf(x: FloatArray) -> FloatArray:
    phi: FloatArray = 0.5 * _erfc(-np.asarray(x, dtype=np.float64) / math.sqrt(2.0))
    return phi


@dataclass(frozen=True, slots=True, eq=False)
class LinkModel:
    """Links between nodes of one mission: R_C, ``[radio]``, and the world in between."""

    comm_range_m: float
    radio: RadioParams = field(default_factory=RadioParams)
    terrain: Terrain | None = None  # required when radio.line_of_sight
    obstacles: Obstacles = field(default_factory=Obstacles.none)
    _tops_m: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.comm_range_m) and self.comm_range_m > 0):
            raise ValueError(f"comm_range_m must be a positive number, got {self.comm_range_m}")
        if self.radio.line_of_sight and self.terrain is None:
            raise ValueError("radio.line_of_sight needs the terrain")
        tops = (
            obstacle_tops_m(self.terrain, self.obstacles)
            if self.terrain is not None
            else np.full(len(self.obstacles), np.inf)
        )
        object.__setattr__(self, "_tops_m", tops)

    @classmethod
    def from_mission(cls, mission: Mission) -> LinkModel:
        """R_C, ``[radio]``, terrain and obstacles of a loaded mission."""
        return cls(
            comm_range_m=float(mission.uav.comm_range),
            radio=mission.radio,
            terrain=mission.terrain,
            obstacles=mission.obstacles,
        )

    @property
    def reach_m(self) -> float:
        """Where the radio's range ends: R_C plus ``radio.range_margin_m``."""
        return self.comm_range_m + self.radio.range_margin_m

    @property
    def hop_latency_s(self) -> float:
        return self.radio.hop_latency_ms / 1000.0

    def links(self, a: npt.ArrayLike, b: npt.ArrayLike) -> Links:
        """Pairs (n, 3) ``a`` and ``b`` ([x, y, z_amsl]) -> their links."""
        pa = np.asarray(a, dtype=np.float64).reshape(-1, 3)
        pb = np.asarray(b, dtype=np.float64).reshape(-1, 3)
        pa, pb = np.broadcast_arrays(pa, pb)
        delta = pb - pa
        distance = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        in_range = distance <= self.reach_m
        sight = np.ones(len(pa), dtype=bool)
        if self.radio.line_of_sight and self.terrain is not None:
            near = np.flatnonzero(in_range)  # beyond R_C the answer is no anyway
            sight[near] = line_of_sight(
                self.terrain,
                self.obstacles,
                pa[near],
                pb[near],
                step_m=self.radio.los_step_m,
                clearance_m=self.radio.los_clearance_m,
                tops_m=self._tops_m,
            )
        loss = loss_probability(distance, self.reach_m, self.radio)
        loss = np.where(in_range & sight, loss, 1.0)
        return Links(distance, in_range, sight, loss, self.hop_latency_s)

    def all_pairs(self, positions_m: npt.ArrayLike) -> tuple[tuple[IntArray, IntArray], Links]:
        """Every pair i < j of ``positions_m`` (n, 3): ((i, j) index arrays, their links)."""
        p = np.asarray(positions_m, dtype=np.float64).reshape(-1, 3)
        i, j = np.triu_indices(len(p), k=1)
        return (i, j), self.links(p[i], p[j])


def delivered(rng: np.random.Generator, loss_probabilities: npt.ArrayLike) -> bool:
    """One packet over hops with these loss probabilities: does it arrive? (one draw a hop)"""
    p = np.asarray(loss_probabilities, dtype=np.float64).reshape(-1)
    if not p.any():  # a lossless route draws nothing: the paper's model leaves rng alone
        return True
    return bool(np.all(rng.random(p.size) >= p))
