"""Request streams: Poisson arrivals with uniform origins and destinations, and TLC replay/resample.

A request stream is data (:class:`rsopt.core.model.Requests`). A :class:`Demand` turns a network, a random
generator and a horizon into one; the same generator state gives the same stream, element for element.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Requests
from rsopt.core.network import Point, RoadNetwork
from rsopt.instances.tlc import TlcTrips

#: Trips shorter than this (network distance, m) are redrawn (docs/instances.md).
MIN_TRIP_M = 100.0

_MAX_ROUNDS = 1000  # redraw rounds before deciding that a network has no pair far enough apart

Mode = Literal["poisson", "replay", "resample"]


# ---------------------------------------------------------------------------------------- points
def random_edge_points(
    network: RoadNetwork,
    n: int,
    rng: np.random.Generator,
    *,
    min_edge_m: float = 0.0,
    margin_m: float = 0.0,
) -> list[Point]:
    """``n`` points uniform by length over the network's edges.

    Parameters
    ----------
    min_edge_m
        Only edges at least this long are used.
    margin_m
        Points stay this far from both ends of their edge; the draw is uniform over what remains, so an
        edge weighs ``length - 2 * margin_m``.
    """
    length = np.asarray(network.edge_length, dtype=np.float64)
    usable = length - 2.0 * margin_m
    eligible = (length >= min_edge_m) & (usable > 0)
    if not eligible.any():
        raise InputError(
            f"network {network.name!r}: no edge of at least {min_edge_m:g} m with {margin_m:g} m clear of its ends"
        )
    weight = np.where(eligible, usable, 0.0)
    edges = rng.choice(network.n_edges, size=n, p=weight / weight.sum())
    offsets = margin_m + rng.random(n) * usable[edges]
    return [network.edge_point(int(e), float(s)) for e, s in zip(edges, offsets, strict=True)]


def pair_distances(network: RoadNetwork, xs: list[Point], ys: list[Point]) -> np.ndarray:
    """``d(x_k, y_k)`` for every ``k`` (docs/formulation.md, Conventions), vectorized over the pairs."""
    ex = np.array([network.exit_of(x) for x in xs], dtype=np.float64).reshape(-1, 2)
    en = np.array([network.entry_of(y) for y in ys], dtype=np.float64).reshape(-1, 2)
    d = ex[:, 1] + network.dist[ex[:, 0].astype(np.int64), en[:, 0].astype(np.int64)] + en[:, 1]
    xe = np.array([x.edge for x in xs], dtype=np.int64)
    ye = np.array([y.edge for y in ys], dtype=np.int64)
    xo = np.array([x.offset for x in xs], dtype=np.float64)
    yo = np.array([y.offset for y in ys], dtype=np.float64)
    ahead = (xe >= 0) & (xe == ye) & (yo >= xo)
    return np.where(ahead, yo - xo, d)


# ---------------------------------------------------------------------------------------- times
def poisson_times(rate_per_min: float, until_s: float, rng: np.random.Generator) -> np.ndarray:
    """Arrival times (s) of a Poisson process of ``rate_per_min`` on ``(0, until_s]``."""
    _check_rate(rate_per_min)
    if not (math.isfinite(until_s) and until_s >= 0):
        raise InputError(f"demand horizon {until_s!r} s is not a finite number >= 0")
    mean_gap = 60.0 / rate_per_min
    chunk = max(16, int(until_s / mean_gap * 1.1) + 16)
    parts: list[np.ndarray] = []
    last = 0.0
    while last <= until_s:
        t = last + np.cumsum(rng.exponential(mean_gap, size=chunk))
        parts.append(t)
        last = float(t[-1])
    times = np.concatenate(parts)
    return times[times <= until_s]


def _check_rate(rate_per_min: float) -> None:
    try:
        rate = float(rate_per_min)
    except (TypeError, ValueError):
        rate = math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"demand rate {rate_per_min!r} is not a positive number of requests per minute")


# ---------------------------------------------------------------------------------------- streams
def poisson_requests(
    network: RoadNetwork,
    rate_per_min: float,
    until_s: float,
    rng: np.random.Generator,
    *,
    min_trip_m: float = MIN_TRIP_M,
) -> Requests:
    """Poisson arrivals; origin and destination uniform by edge length, the pair redrawn while
    ``d(o, r) < min_trip_m``.

    Redrawing the pair (not only the destination) keeps origins and destinations exchangeable: the
    result is the uniform pair distribution conditioned on ``d(o, r) >= min_trip_m``.
    """
    longest = float(network.diameter) + 2.0 * float(network.edge_length.max())
    if longest < min_trip_m:
        raise InputError(
            f"network {network.name!r}: no origin-destination pair can be {min_trip_m:g} m apart "
            f"(longest possible trip {longest:.0f} m)"
        )
    times = poisson_times(rate_per_min, until_s, rng)
    n = len(times)
    origin: list[Point | None] = [None] * n
    dest: list[Point | None] = [None] * n
    pending = np.arange(n)
    for _ in range(_MAX_ROUNDS):
        if len(pending) == 0:
            break
        o = random_edge_points(network, len(pending), rng)
        r = random_edge_points(network, len(pending), rng)
        d = pair_distances(network, o, r)
        ok = d >= min_trip_m
        for k in np.flatnonzero(ok):
            origin[int(pending[k])] = o[k]
            dest[int(pending[k])] = r[k]
        pending = pending[~ok]
    else:
        if len(pending):
            raise InputError(
                f"network {network.name!r}: almost no origin-destination pair is {min_trip_m:g} m apart"
            )
    return Requests(
        time=times, origin=tuple(p for p in origin if p is not None),
        destination=tuple(p for p in dest if p is not None),
        source=f"poisson {rate_per_min:g}/min on {network.name}",
        meta={"mode": "poisson", "rate_per_min": float(rate_per_min), "min_trip_m": float(min_trip_m),
              "until_s": float(until_s)},
    )


def replay_requests(trips: TlcTrips, until_s: float | None = None) -> Requests:
    """The trips at their real pickup times, shifted so that the first is at 0, up to ``until_s``.

    Ride-hail records (fhvhv) carry what the operator did for each request: ``meta`` then holds its
    ``observed_wait_s`` and ``observed_ride_s``, by request, for the ``observed`` row of a comparison.
    """
    t = trips.times_s()
    keep = np.arange(len(t)) if until_s is None else np.flatnonzero(t <= until_s)
    observed = {} if trips.observed_wait_s is None or trips.observed_ride_s is None else {
        "observed_wait_s": tuple(float(x) for x in trips.observed_wait_s[keep]),
        "observed_ride_s": tuple(float(x) for x in trips.observed_ride_s[keep])}
    return Requests(
        time=t[keep],
        origin=tuple(trips.origin[int(k)] for k in keep),
        destination=tuple(trips.destination[int(k)] for k in keep),
        source=f"tlc replay {trips.source}",
        meta={"mode": "replay", "file": trips.source, "tlc_row": tuple(int(r) for r in trips.row[keep]),
              "first_pickup": str(trips.pickup_time[0]) if len(trips) else None, **observed},
    )


def resample_requests(
    trips: TlcTrips, rate_per_min: float, until_s: float, rng: np.random.Generator
) -> Requests:
    """Poisson arrival times at ``rate_per_min``, each with a real origin-destination pair drawn
    uniformly (with replacement) from ``trips``."""
    times = poisson_times(rate_per_min, until_s, rng)
    pick = rng.integers(0, len(trips), size=len(times))
    return Requests(
        time=times,
        origin=tuple(trips.origin[int(k)] for k in pick),
        destination=tuple(trips.destination[int(k)] for k in pick),
        source=f"tlc resample {trips.source} at {rate_per_min:g}/min",
        meta={"mode": "resample", "file": trips.source, "rate_per_min": float(rate_per_min),
              "pairs": len(trips), "tlc_row": tuple(int(r) for r in trips.row[pick]),
              "until_s": float(until_s)},
    )


# ---------------------------------------------------------------------------------------- demand models
class Demand(Protocol):
    """How an instance makes its request stream."""

    @property
    def rate_per_min(self) -> float:
        """Requests per minute at the instance's own settings (measured, for TLC data)."""
        ...

    def describe(self) -> str:
        """One line for listings: ``"poisson 3/min"``, ``"tlc resample ..."``."""
        ...

    def requests(
        self, network: RoadNetwork, rng: np.random.Generator, *, until_s: float,
        rate_per_min: float | None = None, mode: Mode | None = None,
    ) -> Requests:
        """The stream up to ``until_s``; a rate overrides the instance's own."""
        ...

    def report(self) -> dict[str, Any]:
        """Facts about the data behind the demand (match reports, measured rates)."""
        ...


@dataclass(frozen=True)
class PoissonDemand:
    """Poisson arrivals, origins and destinations uniform by edge length, trips of at least 100 m."""

    rate_per_min: float
    min_trip_m: float = MIN_TRIP_M

    def __post_init__(self) -> None:
        _check_rate(self.rate_per_min)
        if not (math.isfinite(self.min_trip_m) and self.min_trip_m >= 0):
            raise InputError(f"minimum trip length {self.min_trip_m!r} m is not a number >= 0")

    def describe(self) -> str:
        return f"poisson {self.rate_per_min:g}/min, uniform O-D with d(o,r) >= {self.min_trip_m:g} m"

    def requests(
        self, network: RoadNetwork, rng: np.random.Generator, *, until_s: float,
        rate_per_min: float | None = None, mode: Mode | None = None,
    ) -> Requests:
        if mode not in (None, "poisson"):
            raise InputError(f"demand mode {mode!r}: this instance's demand is Poisson")
        rate = self.rate_per_min if rate_per_min is None else rate_per_min
        return poisson_requests(network, rate, until_s, rng, min_trip_m=self.min_trip_m)

    def report(self) -> dict[str, Any]:
        return {"kind": "poisson", "rate_per_min": self.rate_per_min, "min_trip_m": self.min_trip_m}


@dataclass(frozen=True, eq=False)
class TlcDemand:
    """Real TLC trips: *replay* of timestamps, or *resample* of origin-destination pairs.

    Parameters
    ----------
    rate_per_min
        The resample rate at the instance's own settings (the measured real rate).
    replay
        Trips whose real timestamps can be replayed (a full-density slice), or ``None``.
    pairs
        Trips whose origin-destination pairs are resampled, or ``None``.
    prefer_replay
        Replay whenever there is no rate override; otherwise replay only when the horizon fits inside
        the replay slice (a short run), and resample for longer runs.
    """

    rate_per_min: float
    replay: TlcTrips | None = None
    pairs: TlcTrips | None = None
    prefer_replay: bool = False

    def __post_init__(self) -> None:
        _check_rate(self.rate_per_min)
        if self.replay is None and self.pairs is None:
            raise InputError("TLC demand: neither replay trips nor resample pairs")

    @property
    def replay_span_s(self) -> float:
        return float(self.replay.times_s()[-1]) if self.replay is not None and len(self.replay) else 0.0

    def choose(self, until_s: float, rate_per_min: float | None, mode: Mode | None) -> Mode:
        """The mode a request for ``until_s`` seconds at ``rate_per_min`` gets."""
        if mode == "poisson":
            raise InputError("demand mode 'poisson': this instance's demand is TLC data (replay or resample)")
        if mode == "replay":
            if self.replay is None:
                raise InputError("demand mode 'replay': this instance has no replay slice")
            if rate_per_min is not None:
                raise InputError("demand mode 'replay' keeps the real timestamps; a rate needs 'resample'")
            return "replay"
        if mode == "resample" or rate_per_min is not None or self.replay is None:
            return "resample"
        if self.prefer_replay or self.pairs is None or until_s <= self.replay_span_s:
            return "replay"
        return "resample"

    def describe(self) -> str:
        parts = []
        if self.pairs is not None:
            parts.append(f"tlc resample of {len(self.pairs)} real O-D pairs at {self.rate_per_min:.2f}/min")
        if self.replay is not None:
            when = "" if self.prefer_replay or self.pairs is None else f" for runs <= {self.replay_span_s:.0f} s"
            parts.append(f"tlc replay of {len(self.replay)} trips{when}")
        return "; ".join(parts)

    def requests(
        self, network: RoadNetwork, rng: np.random.Generator, *, until_s: float,
        rate_per_min: float | None = None, mode: Mode | None = None,
    ) -> Requests:
        chosen = self.choose(until_s, rate_per_min, mode)
        if chosen == "replay":
            assert self.replay is not None
            return replay_requests(self.replay, until_s)
        source = self.pairs if self.pairs is not None else self.replay
        assert source is not None
        return resample_requests(source, self.rate_per_min if rate_per_min is None else rate_per_min,
                                 until_s, rng)

    def report(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": "tlc", "rate_per_min": self.rate_per_min}
        if self.replay is not None:
            out["replay"] = self.replay.report.as_dict() | {
                "measured_rate_per_min": self.replay.measured_rate_per_min(),
                "span_s": self.replay_span_s,
            }
        if self.pairs is not None:
            out["pairs"] = self.pairs.report.as_dict()
        return out
