"""The instance registry: the four named instances, their fleets and demands, custom instances."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from rsopt import instances
from rsopt.core.errors import InputError
from rsopt.instances.registry import DATA, MIDTOWN_NET, START_MARGIN_M, START_MIN_EDGE_M, TLC_HEAD, in_nyc_window

NAMES = ["aa-downtown", "grid-11", "nyc-10x10", "nyc-midtown"]
PAPER = {  # the paper's §V: fleet size, measured deliveries
    "aa-downtown": (7, 30),
    "nyc-10x10": (8, 50),
    "nyc-midtown": (38, 160),
}


def test_names() -> None:
    """The registry lists the four paper instances and the scale one."""
    assert instances.names() == sorted([*NAMES, "nyc-midtown-1000"])


def test_scale_instance() -> None:
    """``nyc-midtown-1000``: the midtown network, 1,000 vehicles of 4 seats, resampled TLC pairs at 5,000/h."""
    inst = instances.get("nyc-midtown-1000")
    mid = instances.get("nyc-midtown")
    assert (inst.network.n_nodes, inst.network.n_edges) == (mid.network.n_nodes, mid.network.n_edges)
    assert inst.vehicles == 1000 and inst.capacity == 4 and inst.rate_per_min == pytest.approx(5000 / 60)
    assert inst.deliveries is None and inst.end_time_s == inst.warmup_s + 3600.0
    req = inst.make_requests(1, until_s=600.0)
    assert req.meta["mode"] == "resample" and len(req) == pytest.approx(833, rel=0.15)
    assert len(inst.make_fleet(1)) == 1000


@pytest.mark.parametrize("name", NAMES)
def test_instance_loads_with_paper_settings(name: str) -> None:
    """Each instance loads, is strongly connected, and has the paper's fleet, capacity and warm-up."""
    inst = instances.get(name)
    assert inst is instances.get(name)  # cached per process
    net = inst.network
    assert net.is_strongly_connected() and net.n_nodes > 100
    assert inst.capacity == 4 and inst.warmup_s == 20 * 60.0 and inst.speed_mps == 10.0
    if name in PAPER:
        assert (inst.vehicles, inst.deliveries) == PAPER[name]
    s = inst.summary()
    for key in ("name", "junctions", "edges", "diameter_m", "demand", "rate_per_min", "vehicles", "capacity",
                "network_report", "tlc"):
        assert key in s
    assert (s["junctions"], s["edges"]) == (net.n_nodes, net.n_edges)
    assert s["diameter_m"] == pytest.approx(net.diameter, abs=0.01)
    json.dumps(s)  # plain JSON types only
    rep = s["network_report"]
    assert rep["input_edges"] - rep["dropped_edges"] == net.n_edges
    assert rep["input_nodes"] - rep["dropped_nodes"] == net.n_nodes
    assert set(inst.data_files) <= {p.name for p in DATA.iterdir()}


@pytest.mark.parametrize("name", NAMES)
def test_fleet_start_rule_and_determinism(name: str) -> None:
    """Fleets start on edges of >= 60 m, 20 m clear of both ends, and a seed fixes them."""
    inst = instances.get(name)
    fleet = inst.make_fleet(3)
    assert len(fleet) == inst.vehicles and set(fleet.capacity) == {4} and set(fleet.speed) == {10.0}
    net = inst.network
    for p in fleet.start:
        assert p.edge >= 0 and net.edge_length[p.edge] >= START_MIN_EDGE_M
        assert START_MARGIN_M <= p.offset <= net.edge_length[p.edge] - START_MARGIN_M
    assert inst.make_fleet(3).start == fleet.start
    assert inst.make_fleet(4).start != fleet.start
    small = inst.make_fleet(3, vehicles=2, capacity=2)
    assert len(small) == 2 and set(small.capacity) == {2}
    assert len(inst.make_fleet(0, vehicles=0)) == 0


@pytest.mark.parametrize("name", NAMES)
def test_requests_are_seeded_and_cover_the_horizon(name: str) -> None:
    """The same seed gives the same requests byte for byte; they cover the horizon at about the rate."""
    inst = instances.get(name)
    a = inst.make_requests(5, until_s=7200.0)
    b = inst.make_requests(5, until_s=7200.0)
    assert a.time.tobytes() == b.time.tobytes() and a.origin == b.origin and a.destination == b.destination
    assert a.time[-1] <= 7200.0
    expected = inst.rate_per_min * 120
    assert abs(len(a) - expected) < 5 * np.sqrt(expected) + 1
    assert inst.make_requests(6, until_s=7200.0).origin != a.origin
    fast = inst.make_requests(5, rate_per_min=2 * inst.rate_per_min, until_s=7200.0)
    assert abs(len(fast) - 2 * expected) < 5 * np.sqrt(2 * expected) + 1
    d = [inst.network.distance(o, r) for o, r in zip(a.origin, a.destination, strict=True)]
    assert np.all(np.isfinite(d)) and min(d) > 0


def test_default_horizon_is_four_hours() -> None:
    """Without a horizon, requests cover 4 h."""
    req = instances.get("grid-11").make_requests(0)
    assert 3.9 * 3600 < req.time[-1] <= 4 * 3600


def test_poisson_instances_keep_trips_over_100m() -> None:
    """Poisson instances redraw trips shorter than 100 m."""
    for name in ("aa-downtown", "grid-11"):
        inst = instances.get(name)
        req = inst.make_requests(1, until_s=3600.0)
        assert min(inst.network.distance(o, r) for o, r in zip(req.origin, req.destination, strict=True)) >= 100.0


def test_nyc_10x10_window() -> None:
    """The window holds 10th to 3rd Avenue and W 23rd to W 32nd Street, and nothing beyond."""
    sumolib = pytest.importorskip("sumolib")
    net = instances.get("nyc-10x10").network
    assert in_nyc_window(net.node_xy).all()
    raw = sumolib.net.readNet(str(DATA / MIDTOWN_NET))
    names = {raw.getEdge(e).getName() for e in net.edge_ids}
    streets = {int(m.group(1)) for n in names if (m := re.match(r"(?:West|East) (\d+)\w\w Street$", n))}
    assert streets == set(range(23, 33))
    avenues = {n for n in names if n.endswith("Avenue") or n == "Park Avenue South"}
    assert {"10th Avenue", "9th Avenue", "8th Avenue", "7th Avenue", "6th Avenue", "5th Avenue",
            "Madison Avenue", "Park Avenue South", "Lexington Avenue", "3rd Avenue"} == avenues


def test_nyc_replay_for_short_runs_resample_otherwise() -> None:
    """NYC instances replay the real slice for short runs and resample real pairs at the real rate after."""
    inst = instances.get("nyc-10x10")
    tlc = inst.summary()["tlc"]
    span = tlc["replay"]["span_s"]
    short = inst.make_requests(0, until_s=span)
    assert short.meta["mode"] == "replay" and len(short) == tlc["replay"]["kept"]
    long = inst.make_requests(0, until_s=3600.0)
    assert long.meta["mode"] == "resample" and long.meta["pairs"] == tlc["pairs"]["kept"]
    assert inst.rate_per_min == pytest.approx(tlc["replay"]["measured_rate_per_min"])
    assert inst.make_requests(0, rate_per_min=16.0, until_s=60.0).meta["mode"] == "resample"
    assert inst.make_requests(0, until_s=3600.0, mode="replay").meta["mode"] == "replay"
    assert "resample" in inst.demand and "replay" in inst.demand


def test_unknown_instance_lists_the_known_ones() -> None:
    """An unknown name is an InputError listing the known names."""
    known = "aa-downtown, grid-11, nyc-10x10, nyc-midtown, nyc-midtown-1000"
    with pytest.raises(InputError, match=f"unknown instance 'nyc'.*{known}"):
        instances.get("nyc")


def test_bad_seeds_are_input_errors() -> None:
    """Seeds are integers >= 0."""
    inst = instances.get("grid-11")
    with pytest.raises(InputError, match="seed"):
        inst.make_fleet(-1)
    with pytest.raises(InputError, match="seed"):
        inst.make_requests(1.5)  # type: ignore[arg-type]


def test_custom_sumo_network_with_trips() -> None:
    """A user's SUMO file and TLC file: replay by default, resample with a rate."""
    inst = instances.custom(str(DATA / MIDTOWN_NET), str(DATA / TLC_HEAD), vehicles=5)
    assert inst.name == "custom:midtown" and inst.vehicles == 5
    req = inst.make_requests(0)
    assert req.meta["mode"] == "replay"
    # The replay runs an hour past its last request, so that the last riders arrive.
    assert inst.end_time_s == pytest.approx(req.time[-1] + 3600.0) and inst.warmup_s == 0.0
    res = instances.custom(str(DATA / MIDTOWN_NET), str(DATA / TLC_HEAD), rate_per_min=12.0)
    assert res.rate_per_min == 12.0 and res.make_requests(0, until_s=600.0).meta["mode"] == "resample"
    assert res.summary()["tlc"]["pairs"]["kept"] == inst.summary()["tlc"]["replay"]["kept"] == len(req)


def test_custom_osm_network_with_poisson(tmp_path: Path) -> None:
    """A user's OSM file goes through netconvert; without trips the demand is Poisson."""
    from tests.support.sumo import grid_osm

    osm = tmp_path / "town.osm"
    osm.write_text(grid_osm())
    inst = instances.custom(str(osm), rate_per_min=2.0)
    assert inst.network.n_nodes == 25 and inst.rate_per_min == 2.0
    assert inst.make_requests(0, until_s=600.0).meta["mode"] == "poisson"
    assert len(inst.make_fleet(0)) == 8


def test_custom_bad_inputs(tmp_path: Path) -> None:
    """Unknown network types and trips that match nothing are InputErrors naming the file."""
    with pytest.raises(InputError, match=r"roads\.shp.*unknown type"):
        instances.custom(str(tmp_path / "roads.shp"))
    csv = tmp_path / "empty.csv"
    csv.write_text("tpep_pickup_datetime,tpep_dropoff_datetime,pickup_longitude,pickup_latitude,"
                   "dropoff_longitude,dropoff_latitude\n")
    with pytest.raises(InputError, match=r"empty\.csv.*no data rows"):
        instances.custom(str(DATA / MIDTOWN_NET), str(csv))
    far = tmp_path / "far.csv"  # a real-looking trip in the Bronx, far outside the map
    far.write_text("tpep_pickup_datetime,tpep_dropoff_datetime,pickup_longitude,pickup_latitude,"
                   "dropoff_longitude,dropoff_latitude\n"
                   "2016-01-29 09:18:19,2016-01-29 09:30:00,-73.90,40.85,-73.89,40.86\n")
    with pytest.raises(InputError, match=r"far\.csv.*no trip could be matched.*outside the network area"):
        instances.custom(str(DATA / MIDTOWN_NET), str(far))


def test_data_ships_inside_the_package() -> None:
    """Instance data is found next to the package, with its attribution, never at a machine path."""
    pkg = Path(instances.__file__).resolve().parent
    assert DATA == pkg / "data"
    text = (DATA / "ATTRIBUTION.md").read_text()
    assert "© OpenStreetMap contributors" in text and "Taxi & Limousine Commission" in text
    for src in pkg.glob("*.py"):
        assert "/work/" not in src.read_text(), src.name
