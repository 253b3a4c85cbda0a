"""Named instances: a road network, a fleet rule and a demand, with the paper's settings (§V).

Every data file an instance needs ships in ``instances/data/`` and is found next to this module, so an
installed package works anywhere; nothing is downloaded. Building an instance reads its files once per
process (:func:`get` is cached); instances are immutable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Fleet, Requests
from rsopt.core.network import RoadNetwork, grid_network
from rsopt.engines.sumo.netfile import load_network, read_sumo_network
from rsopt.instances.demand import Demand, Mode, PoissonDemand, TlcDemand, random_edge_points
from rsopt.instances.matching import EdgeMatcher
from rsopt.instances.tlc import TOLERANCE_M, match_trips

DATA = Path(__file__).resolve().with_name("data")

AA_NET = "annarbor_downtown.net.xml.gz"
MIDTOWN_NET = "midtown.net.xml.gz"
TLC_HEAD = "yellow_tripdata_2016-01_head1999.csv.gz"
TLC_SAMPLE = "yellow_tripdata_2016-01_sample21799.csv.gz"

#: The full-density block of the head file: every trip of Fri 2016-01-29 09:18:19-09:20:52.
TLC_SLICE = ("2016-01-29 09:18:00", "2016-01-29 09:21:00")

#: Nominal vehicle speed (m/s), 36 km/h: an urban free-flow cruising speed under the 25-30 mph
#: (11.2-13.4 m/s) limits of both cities, before traffic lights and turns; edges with lower limits are
#: driven at their limit (docs/formulation.md, Conventions: ``ℓ_e / min(v_j, v_e)``).
SPEED_MPS = 10.0

CAPACITY = 4  # the paper's §V: C_j = 4
WARMUP_S = 20 * 60.0  # A39: 20 minutes of simulated time before measuring
DEFAULT_HORIZON_S = 4 * 3600.0  # requests generated when no horizon is given: ample for every stop rule

#: Fleet start rule (A36 and docs/sumo.md): vehicles start on edges of at least this length, this far from
#: both ends, where the network has such edges (a start right before a junction loses the first turn).
START_MIN_EDGE_M = 60.0
START_MARGIN_M = 20.0

#: The nyc-10x10 window, in midtown's planar frame turned by the Manhattan grid's angle (A43: 29°
#: east of north; 28° measured on the network's edges). ``u`` runs along the streets (east-south-east),
#: ``v`` along the avenues (north-north-east). The window reaches half a block beyond its outer avenues
#: (10th Avenue, 3rd Avenue) and streets (W 23rd, W 32nd Street): 10 avenues x 10 streets, 2.24 km x
#: 0.80 km. Of the 10-avenue x 10-street windows of the network, it holds the most trips of the month
#: sample with both ends matched (152; the slice has too few trips per window, 3 to 8, to rank them).
GRID_ANGLE_DEG = 29.0
NYC_WINDOW_UV = (-488.0, 1754.0, 1528.0, 2326.0)  # u_min, u_max, v_min, v_max (m)


def _to_uv(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    th = math.radians(GRID_ANGLE_DEG)
    x, y = xy[:, 0], xy[:, 1]
    return x * math.cos(th) - y * math.sin(th), x * math.sin(th) + y * math.cos(th)


def in_nyc_window(xy: np.ndarray) -> np.ndarray:
    """Whether planar midtown coordinates, shape ``(n, 2)``, lie inside the nyc-10x10 window."""
    u, v = _to_uv(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
    u0, u1, v0, v1 = NYC_WINDOW_UV
    return (u >= u0) & (u <= u1) & (v >= v0) & (v <= v1)


@dataclass(frozen=True, eq=False)
class Instance:
    """A named experiment setting: network, fleet and demand.

    Attributes
    ----------
    network
        The road network (largest strongly connected component).
    vehicles, capacity
        The paper's fleet size and seat capacity.
    speed_mps
        Nominal vehicle speed used by the engine and the controller (:data:`SPEED_MPS`).
    demand
        One line describing the demand.
    rate_per_min
        The demand's rate at the instance's settings (measured, for TLC data).
    warmup_s, deliveries, end_time_s
        Default stop rule: warm-up, then ``deliveries`` measured deliveries, or run to ``end_time_s``.
    demand_model
        What makes the request stream.
    data_files
        The shipped files the instance is built from.
    sumo_net
        The SUMO network file the network was read from (the ``sumo`` engine cuts it to the
        network's edges); ``None`` where the network is synthetic or came from OSM.
    """

    name: str
    description: str
    network: RoadNetwork
    vehicles: int
    capacity: int
    speed_mps: float
    demand: str
    rate_per_min: float
    warmup_s: float
    deliveries: int | None
    end_time_s: float | None
    demand_model: Demand
    data_files: tuple[str, ...] = ()
    sumo_net: Path | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.vehicles, (int, np.integer)) and self.vehicles >= 0):
            raise InputError(f"instance {self.name!r}: vehicles {self.vehicles!r} is not an integer >= 0")
        if not (isinstance(self.capacity, (int, np.integer)) and self.capacity >= 1):
            raise InputError(f"instance {self.name!r}: capacity {self.capacity!r} is not an integer >= 1")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise InputError(f"instance {self.name!r}: speed {self.speed_mps!r} m/s is not > 0")
        if not (math.isfinite(self.rate_per_min) and self.rate_per_min > 0):
            raise InputError(f"instance {self.name!r}: rate {self.rate_per_min!r}/min is not > 0")
        if not (math.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise InputError(f"instance {self.name!r}: warm-up {self.warmup_s!r} s is not >= 0")
        if self.deliveries is not None and self.deliveries < 1:
            raise InputError(f"instance {self.name!r}: deliveries {self.deliveries!r} is not >= 1")
        if self.end_time_s is not None and not (self.end_time_s > 0):
            raise InputError(f"instance {self.name!r}: end time {self.end_time_s!r} s is not > 0")

    def make_fleet(self, seed: int, vehicles: int | None = None, capacity: int | None = None) -> Fleet:
        """The fleet pre-loaded at ``t = 0`` (A36): empty vehicles at random edge points, seeded.

        Start points are uniform by length over the parts of edges of at least 60 m that are 20 m clear
        of both ends (docs/sumo.md), or over all edges where the network has no edge that long.
        """
        n = self.vehicles if vehicles is None else vehicles
        c = self.capacity if capacity is None else capacity
        if not (isinstance(n, (int, np.integer)) and n >= 0):
            raise InputError(f"instance {self.name!r}: vehicles {n!r} is not an integer >= 0")
        if not (isinstance(c, (int, np.integer)) and c >= 1):
            raise InputError(f"instance {self.name!r}: capacity {c!r} is not an integer >= 1")
        rng = np.random.default_rng([_seed(seed), 1])
        net = self.network
        if np.any(net.edge_length >= max(START_MIN_EDGE_M, 2 * START_MARGIN_M)):
            start = random_edge_points(net, int(n), rng, min_edge_m=START_MIN_EDGE_M, margin_m=START_MARGIN_M)
        else:
            start = random_edge_points(net, int(n), rng)
        return Fleet(
            capacity=np.full(int(n), int(c), dtype=np.int64),
            speed=np.full(int(n), float(self.speed_mps)),
            start=tuple(start),
        )

    def make_requests(
        self,
        seed: int,
        rate_per_min: float | None = None,
        until_s: float | None = None,
        *,
        mode: Mode | None = None,
    ) -> Requests:
        """The request stream up to ``until_s`` seconds, seeded.

        The default horizon is the instance's end time, or 4 h when it stops on deliveries instead.

        A rate overrides the instance's own; for TLC demand it switches replay to resample at that rate.
        ``mode`` forces ``"replay"`` or ``"resample"`` for TLC demand.
        """
        if until_s is not None:
            horizon = float(until_s)
        else:
            horizon = self.end_time_s if self.end_time_s is not None else DEFAULT_HORIZON_S
        rng = np.random.default_rng([_seed(seed), 2])
        return self.demand_model.requests(self.network, rng, until_s=horizon, rate_per_min=rate_per_min,
                                          mode=mode)

    def summary(self) -> dict[str, Any]:
        """Sizes, settings, and what building the instance dropped (network and TLC reports)."""
        net = self.network
        demand_report = self.demand_model.report()
        return {
            "name": self.name,
            "description": self.description,
            "junctions": net.n_nodes,
            "edges": net.n_edges,
            "diameter_m": round(float(net.diameter), 2),
            "total_length_km": round(float(net.edge_length.sum()) / 1000.0, 3),
            "demand": self.demand,
            "rate_per_min": round(float(self.rate_per_min), 4),
            "vehicles": int(self.vehicles),
            "capacity": int(self.capacity),
            "speed_mps": float(self.speed_mps),
            "warmup_s": float(self.warmup_s),
            "deliveries": self.deliveries,
            "end_time_s": self.end_time_s,
            "network_report": net.report.as_dict() if net.report is not None else None,
            "tlc": demand_report if demand_report.get("kind") == "tlc" else None,
            "demand_report": demand_report,
            "data_files": list(self.data_files),
        }


def _seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed {seed!r} is not an integer >= 0")
    return int(seed)


def _data(name: str) -> Path:
    path = DATA / name
    if not path.is_file():
        raise InputError(f"instance data file {name!r} is missing from {str(DATA)!r} (reinstall rsopt)")
    return path


# ---------------------------------------------------------------------------------------- the instances
def _aa_downtown() -> Instance:
    net = read_sumo_network(_data(AA_NET), name="aa-downtown")
    demand = PoissonDemand(3.0)
    return Instance(
        name="aa-downtown",
        description="Ann Arbor, MI, downtown and Central Campus (OSM 2018 via netconvert), Poisson 3/min, "
        "7 vehicles (paper Tables I-III)",
        network=net, vehicles=7, capacity=CAPACITY, speed_mps=SPEED_MPS,
        demand=demand.describe(), rate_per_min=demand.rate_per_min,
        warmup_s=WARMUP_S, deliveries=30, end_time_s=None, demand_model=demand, data_files=(AA_NET,),
        sumo_net=_data(AA_NET),
    )


def _tlc_instance(
    name: str, description: str, net: RoadNetwork, vehicles: int, deliveries: int
) -> Instance:
    matcher = EdgeMatcher(net)
    replay = match_trips(net, _data(TLC_HEAD), time_window=TLC_SLICE, matcher=matcher)
    pairs = match_trips(net, _data(TLC_SAMPLE), matcher=matcher)
    # The real rate: trips with both ends matched in the full-density slice, per minute.
    demand = TlcDemand(rate_per_min=replay.measured_rate_per_min(), replay=replay, pairs=pairs)
    return Instance(
        name=name, description=description, network=net, vehicles=vehicles, capacity=CAPACITY,
        speed_mps=SPEED_MPS, demand=demand.describe(), rate_per_min=demand.rate_per_min,
        warmup_s=WARMUP_S, deliveries=deliveries, end_time_s=None, demand_model=demand,
        data_files=(MIDTOWN_NET, TLC_HEAD, TLC_SAMPLE), sumo_net=_data(MIDTOWN_NET),
    )


def _nyc_10x10() -> Instance:
    net = read_sumo_network(_data(MIDTOWN_NET), name="nyc-10x10", keep_xy=in_nyc_window,
                            area="the 10x10 window (10th-3rd Ave, W 23rd-W 32nd St)")
    return _tlc_instance(
        "nyc-10x10",
        "Manhattan, 10 avenues x 10 streets (10th-3rd Ave, W 23rd-W 32nd St) cut from midtown, "
        "TLC January 2016 trips, 8 vehicles (paper Tables IV-V)",
        net, vehicles=8, deliveries=50,
    )


def _nyc_midtown() -> Instance:
    net = read_sumo_network(_data(MIDTOWN_NET), name="nyc-midtown")
    return _tlc_instance(
        "nyc-midtown",
        "Manhattan, the whole midtown network (its drivable part: W 13th-W 38th St, 11th-3rd Ave), "
        "TLC January 2016 trips, 38 vehicles (paper Tables VI-VIII, X)",
        net, vehicles=38, deliveries=160,
    )


#: Requests per minute of ``nyc-midtown-1000``: 5,000 an hour.
SCALE_RATE_PER_MIN = 5000.0 / 60.0


def _nyc_midtown_1000() -> Instance:
    net = read_sumo_network(_data(MIDTOWN_NET), name="nyc-midtown")
    pairs = match_trips(net, _data(TLC_SAMPLE), matcher=EdgeMatcher(net))
    # Resampled only: the real slice (about 10/min on this network) is far too thin for 1,000 vehicles.
    demand = TlcDemand(rate_per_min=SCALE_RATE_PER_MIN, pairs=pairs)
    return Instance(
        name="nyc-midtown-1000",
        description="the nyc-midtown network at city scale: 1,000 vehicles, TLC January 2016 O-D pairs "
        "resampled at 5,000 requests/hour, one simulated hour after the warm-up",
        network=net, vehicles=1000, capacity=CAPACITY, speed_mps=SPEED_MPS,
        demand=demand.describe(), rate_per_min=demand.rate_per_min,
        warmup_s=WARMUP_S, deliveries=None, end_time_s=WARMUP_S + 3600.0, demand_model=demand,
        data_files=(MIDTOWN_NET, TLC_SAMPLE), sumo_net=_data(MIDTOWN_NET),
    )


def _grid_11() -> Instance:
    net = grid_network(11, 11, 150.0, name="grid-11")
    demand = PoissonDemand(3.0)
    return Instance(
        name="grid-11",
        description="synthetic 11x11 two-way grid, 150 m blocks (diameter 3000 m = D), Poisson 3/min, "
        "7 vehicles: fast tests",
        network=net, vehicles=7, capacity=CAPACITY, speed_mps=SPEED_MPS,
        demand=demand.describe(), rate_per_min=demand.rate_per_min,
        warmup_s=WARMUP_S, deliveries=30, end_time_s=None, demand_model=demand,
    )


_BUILDERS: dict[str, Callable[[], Instance]] = {
    "aa-downtown": _aa_downtown,
    "nyc-10x10": _nyc_10x10,
    "nyc-midtown": _nyc_midtown,
    "nyc-midtown-1000": _nyc_midtown_1000,
    "grid-11": _grid_11,
}


def names() -> list[str]:
    """The names of the shipped instances."""
    return sorted(_BUILDERS)


def get(name: str) -> Instance:
    """The instance called ``name``, built on first use and cached for the process."""
    if name not in _BUILDERS:
        raise InputError(f"unknown instance {name!r} (known: {', '.join(names())})")
    return _build(name)


@cache
def _build(name: str) -> Instance:
    return _BUILDERS[name]()


def aa_downtown() -> Instance:
    """``aa-downtown`` (the entry point of the ``rsopt.instances`` group)."""
    return get("aa-downtown")


def nyc_10x10() -> Instance:
    """``nyc-10x10``."""
    return get("nyc-10x10")


def nyc_midtown() -> Instance:
    """``nyc-midtown``."""
    return get("nyc-midtown")


def nyc_midtown_1000() -> Instance:
    """``nyc-midtown-1000``."""
    return get("nyc-midtown-1000")


def grid_11() -> Instance:
    """``grid-11``."""
    return get("grid-11")


REPLAY_DRAIN_S = 3600.0  # a custom replay runs this long after its last request


def custom(
    network_path: str,
    trips_path: str | None = None,
    *,
    vehicles: int = 8,
    capacity: int = 4,
    rate_per_min: float | None = None,
    trips_kind: str | None = None,
    zones: str | None = None,
    zone_rule: str = "random-edge",
    zone_seed: int = 0,
    trips_window: str | None = None,
) -> Instance:
    """An instance on a user's own network and, optionally, TLC trips.

    Parameters
    ----------
    network_path
        A SUMO (``.net.xml[.gz]``) or OSM (``.osm``, ``.osm.xml``, ``.osm.xml.gz``) file.
    trips_path
        A TLC trip file, Parquet or CSV, of any kind (yellow, green, fhv, fhvhv: told by its columns, or
        ``trips_kind``); records with zone numbers need ``zones`` (the taxi-zone file), mapped by
        ``zone_rule`` and ``zone_seed`` (:func:`rsopt.instances.tlc.match_trips`); ``trips_window``
        (``"FIRST,LAST"``, two timestamps) keeps the trips requested between them, filtered while the file
        is read. Without it, the demand is Poisson with uniform origins and destinations.
    rate_per_min
        Without trips: the Poisson rate (default 3/min). With trips: resample the real pairs at this
        rate; ``None`` replays the real timestamps.
    """
    net = load_network(network_path)
    label = f"custom:{net.name}"
    files: tuple[str, ...] = (str(network_path),)
    demand: Demand
    if trips_path is None:
        demand = PoissonDemand(3.0 if rate_per_min is None else rate_per_min)
        warmup, end = WARMUP_S, WARMUP_S + 3600.0
    else:
        window = None if trips_window is None else tuple(x.strip() for x in trips_window.split(","))
        if window is not None and len(window) != 2:
            raise InputError(f"--trips-window {trips_window!r} is not FIRST,LAST (two timestamps "
                             "YYYY-MM-DD HH:MM:SS)")
        trips = match_trips(net, trips_path, tolerance_m=TOLERANCE_M, kind=trips_kind, zones=zones,
                            zone_rule=zone_rule, zone_seed=zone_seed,
                            time_window=window)
        if rate_per_min is None:
            rate = trips.measured_rate_per_min()
            demand = TlcDemand(rate_per_min=rate, replay=trips, pairs=trips, prefer_replay=True)
        else:
            demand = TlcDemand(rate_per_min=rate_per_min, pairs=trips)
        files += (str(trips_path),) + ((str(zones),) if zones else ())
        if rate_per_min is None:
            # A replay is the real period: no warm-up to discard; it runs an hour past the last request
            # so that the last riders can arrive, and every trip delivered by then is measured.
            warmup, end = 0.0, float(trips.times_s()[-1]) + REPLAY_DRAIN_S
        else:
            warmup, end = WARMUP_S, WARMUP_S + 3600.0
    return Instance(
        name=label, description=f"user network {network_path}" + (f", trips {trips_path}" if trips_path else ""),
        network=net, vehicles=vehicles, capacity=capacity, speed_mps=SPEED_MPS,
        demand=demand.describe(), rate_per_min=demand.rate_per_min,
        warmup_s=warmup, deliveries=None, end_time_s=end, demand_model=demand, data_files=files,
        sumo_net=Path(network_path) if str(network_path).lower().endswith((".net.xml", ".net.xml.gz")) else None,
    )
