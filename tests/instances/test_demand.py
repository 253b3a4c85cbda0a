"""Demand: Poisson streams, TLC cleaning and matching, replay and resample."""

from __future__ import annotations

import dataclasses
import gzip
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pyproj import Transformer

from rsopt.core.errors import InputError
from rsopt.core.network import GeoReference, Point, RoadNetwork, build_network, grid_network
from rsopt.engines.sumo.netfile import read_sumo_network
from rsopt.instances.demand import (
    PoissonDemand,
    TlcDemand,
    pair_distances,
    poisson_requests,
    poisson_times,
    random_edge_points,
    replay_requests,
    resample_requests,
)
from rsopt.instances.matching import EdgeMatcher, edge_polylines, shape_xy
from rsopt.instances.registry import DATA, MIDTOWN_NET, TLC_HEAD, TLC_SAMPLE, TLC_SLICE
from rsopt.instances.tlc import COLUMNS, COORDS, match_trips

UTM18 = "+proj=utm +zone=18 +ellps=WGS84 +datum=WGS84 +units=m +no_defs"
OFFSET = (-583620.04, -4509691.89)  # midtown's netOffset: the grid sits in Manhattan


@pytest.fixture(scope="module")
def midtown() -> RoadNetwork:
    return read_sumo_network(DATA / MIDTOWN_NET, name="midtown")


def geo_grid() -> RoadNetwork:
    """A 5x5 two-way grid (150 m) with a geo-reference placing it in Manhattan."""
    net = grid_network(5, 5, 150.0, name="geo-grid")
    return dataclasses.replace(net, geo=GeoReference(UTM18, OFFSET, (-74.01, 40.72, -73.95, 40.77)))


def lonlat(xy: tuple[float, float]) -> tuple[float, float]:
    tr = Transformer.from_crs(UTM18, "EPSG:4326", always_xy=True)
    return tr.transform(xy[0] - OFFSET[0], xy[1] - OFFSET[1])


def line_network(lengths: tuple[float, ...]) -> RoadNetwork:
    """A two-way line of junctions with the given block lengths."""
    xs = np.concatenate([[0.0], np.cumsum(lengths)])
    edges = []
    for i, length in enumerate(lengths):
        edges += [(f"{i}+", i, i + 1, length, 10.0), (f"{i}-", i + 1, i, length, 10.0)]
    return build_network("line", [str(i) for i in range(len(xs))], np.column_stack([xs, 0 * xs]), edges)


# ---------------------------------------------------------------------------------------- Poisson
def test_poisson_times_rate_and_determinism() -> None:
    """Arrival counts match the rate within a few standard deviations; a seed fixes the stream."""
    counts = [len(poisson_times(3.0, 600 * 60.0, np.random.default_rng([s, 2]))) for s in range(5)]
    assert abs(np.mean(counts) - 1800) < 4 * np.sqrt(1800 / 5)
    a = poisson_times(3.0, 3600.0, np.random.default_rng(11))
    b = poisson_times(3.0, 3600.0, np.random.default_rng(11))
    assert np.array_equal(a, b) and np.all(np.diff(a) >= 0) and a[-1] <= 3600.0 and a[0] > 0
    assert not np.array_equal(a[:10], poisson_times(3.0, 3600.0, np.random.default_rng(12))[:10])


def test_edge_points_uniform_by_length() -> None:
    """Points fall on edges in proportion to length, uniformly along them."""
    net = line_network((100.0, 900.0))
    pts = random_edge_points(net, 20000, np.random.default_rng(3))
    long = {net.edge_index("1+"), net.edge_index("1-")}
    frac = np.mean([p.edge in long for p in pts if p.edge >= 0])
    assert abs(frac - 0.9) < 0.01
    rel = [p.offset / net.edge_length[p.edge] for p in pts if p.edge >= 0]
    assert abs(np.mean(rel) - 0.5) < 0.01


def test_edge_points_margin_and_minimum_length() -> None:
    """Start-rule points use only long edges and keep clear of their ends."""
    net = line_network((30.0, 200.0, 50.0))
    pts = random_edge_points(net, 500, np.random.default_rng(5), min_edge_m=60.0, margin_m=20.0)
    assert all(net.edge_length[p.edge] >= 60.0 for p in pts)
    assert all(20.0 <= p.offset <= net.edge_length[p.edge] - 20.0 for p in pts)
    with pytest.raises(InputError, match="no edge of at least 500 m"):
        random_edge_points(net, 1, np.random.default_rng(0), min_edge_m=500.0)


def test_pair_distances_match_network_distance() -> None:
    """The vectorized pair distance equals RoadNetwork.distance, pair by pair."""
    net = grid_network(4, 4, 150.0)
    rng = np.random.default_rng(9)
    xs, ys = random_edge_points(net, 300, rng), random_edge_points(net, 300, rng)
    xs[0], ys[0] = net.edge_point(5, 10.0), net.edge_point(5, 100.0)  # same edge, ahead
    xs[1], ys[1] = net.edge_point(5, 100.0), net.edge_point(5, 10.0)  # same edge, behind
    d = pair_distances(net, xs, ys)
    assert np.allclose(d, [net.distance(x, y) for x, y in zip(xs, ys, strict=True)])


def test_poisson_requests_respect_100m_rule() -> None:
    """Every trip is at least 100 m long; without the rule some would not be; seeds reproduce."""
    net = grid_network(3, 3, 150.0)
    req = poisson_requests(net, 6.0, 3 * 3600.0, np.random.default_rng([4, 2]))
    d = pair_distances(net, list(req.origin), list(req.destination))
    assert len(req) > 900 and d.min() >= 100.0
    free = poisson_requests(net, 6.0, 3 * 3600.0, np.random.default_rng([4, 2]), min_trip_m=0.0)
    assert pair_distances(net, list(free.origin), list(free.destination)).min() < 100.0
    again = poisson_requests(net, 6.0, 3 * 3600.0, np.random.default_rng([4, 2]))
    assert np.array_equal(req.time, again.time) and req.origin == again.origin
    assert req.destination == again.destination
    assert req.meta["mode"] == "poisson"


def test_poisson_on_too_small_network_is_an_input_error() -> None:
    """A network with no pair 100 m apart cannot host the Poisson demand."""
    with pytest.raises(InputError, match="'line'.*100 m apart"):
        poisson_requests(line_network((20.0,)), 3.0, 600.0, np.random.default_rng(0))


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_rates_are_input_errors(rate: float) -> None:
    """A rate must be a positive finite number."""
    with pytest.raises(InputError, match="rate"):
        PoissonDemand(rate)


# ---------------------------------------------------------------------------------------- TLC, synthetic
def tlc_row(pick: str, drop: str, o: tuple[float, float] | None, r: tuple[float, float] | None) -> dict:
    olon, olat = lonlat(o) if o else ("", "")
    rlon, rlat = lonlat(r) if r else ("", "")
    return {
        "VendorID": 2, "tpep_pickup_datetime": pick, "tpep_dropoff_datetime": drop, "passenger_count": 1,
        "pickup_longitude": olon, "pickup_latitude": olat, "dropoff_longitude": rlon, "dropoff_latitude": rlat,
    }


T0, T1 = "2016-01-29 09:18:30", "2016-01-29 09:30:00"


def synthetic_csv(path: Path) -> Path:
    """One row per drop reason, and two good rows (the second one earlier)."""
    rows = [
        tlc_row(T0, T1, (75.0, 2.0), (302.0, 450.0)),  # good
        tlc_row(T0, T1, None, (302.0, 450.0)),  # coordinates missing
        tlc_row(T0, T1, (75.0, 2.0), (302.0, 450.0)) | {"dropoff_longitude": 0.0},  # zero
        tlc_row(T0, T0, (75.0, 2.0), (302.0, 450.0)),  # duration 0
        tlc_row("not a time", T1, (75.0, 2.0), (302.0, 450.0)),  # unreadable time
        tlc_row(T0, T1, (-500.0, -500.0), (302.0, 450.0)),  # outside the area
        tlc_row(T0, T1, (75.0, 75.0), (302.0, 450.0)),  # pickup in a block's middle, 75 m from streets
        tlc_row(T0, T1, (75.0, 2.0), (375.0, 225.0)),  # drop-off in a block's middle
        tlc_row(T0, T1, (75.0, 2.0), (75.0, 2.0)),  # pickup and drop-off at the same place
        tlc_row("2016-01-29 09:17:00", T1, (451.0, 600.0), (0.0, 10.0)),  # good, earlier
    ]
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def test_synthetic_cleaning_counts_every_reason(tmp_path: Path) -> None:
    """Each bad row is dropped for its own reason; good rows are matched to hand-computed positions."""
    net = geo_grid()
    trips = match_trips(net, synthetic_csv(tmp_path / "trips.csv"))
    rep = trips.report
    assert rep.rows == 10 and rep.kept == 2
    assert dict(rep.dropped) == {
        "time missing or unreadable": 1,
        "coordinates missing or unreadable": 1,
        "coordinates zero": 1,
        "duration <= 0": 1,
        "outside the network area": 1,
        "pickup farther than the tolerance from every edge": 1,
        "drop-off farther than the tolerance from every edge": 1,
        "origin and destination match the same point": 1,
    }
    assert list(trips.row) == [9, 0]  # pickup-time order
    k = 1  # row 0: pickup 2 m off the street y = 0, 75 m along edge 0to1
    assert trips.origin[k] == Point(-1, net.edge_index("0to1"), pytest.approx(75.0, abs=1e-3))
    assert trips.origin_gap_m[k] == pytest.approx(2.0, abs=1e-3)
    assert trips.destination[k].edge == net.edge_index("17to18")  # on y = 450, 2 m east of (300, 450)
    assert trips.destination[k].offset == pytest.approx(2.0, abs=1e-3)
    # Row 9: (451, 600) lies on the top street, 1 m east of (450, 600); (0, 10) on the west avenue.
    # Both directions of a street are equally near; the lower edge index wins.
    assert trips.origin[0] == Point(-1, net.edge_index("23to24"), pytest.approx(1.0, abs=1e-3))
    assert trips.destination[0] == Point(-1, net.edge_index("0to5"), pytest.approx(10.0, abs=1e-3))
    assert list(trips.times_s()) == [0.0, 90.0]


def test_time_window_selects_rows(tmp_path: Path) -> None:
    """Rows outside the pickup time window are counted as such."""
    trips = match_trips(geo_grid(), synthetic_csv(tmp_path / "trips.csv"), time_window=TLC_SLICE)
    assert dict(trips.report.dropped)["pickup outside the time window"] == 1
    assert list(trips.row) == [0]


def test_tlc_bad_inputs(tmp_path: Path) -> None:
    """Missing columns, missing or corrupt files, unmatched trips and networks without geo-reference."""
    net = geo_grid()
    no_cols = tmp_path / "cols.csv"
    pd.DataFrame({"tpep_pickup_datetime": [T0], "pickup_longitude": [-73.99]}).to_csv(no_cols, index=False)
    with pytest.raises(InputError, match=r"cols\.csv.*missing column.*tpep_dropoff_datetime"):
        match_trips(net, no_cols)
    with pytest.raises(InputError, match=r"absent\.csv.*no such file"):
        match_trips(net, tmp_path / "absent.csv")
    bad_gz = tmp_path / "bad.csv.gz"
    bad_gz.write_bytes(gzip.compress(b"a,b\n1,2\n")[:15])
    with pytest.raises(InputError, match=r"bad\.csv\.gz.*not a readable CSV"):
        match_trips(net, bad_gz)
    far = tmp_path / "far.csv"
    pd.DataFrame([tlc_row(T0, T1, (5000.0, 5000.0), (6000.0, 5000.0))]).to_csv(far, index=False)
    with pytest.raises(InputError, match=r"far\.csv.*no trip could be matched.*'geo-grid'"):
        match_trips(net, far)
    with pytest.raises(InputError, match="no geo-reference"):
        match_trips(grid_network(3, 3, 150.0), synthetic_csv(tmp_path / "t.csv"))
    with pytest.raises(InputError, match="tolerance"):
        match_trips(net, synthetic_csv(tmp_path / "t.csv"), tolerance_m=0.0)
    with pytest.raises(InputError, match="time window"):
        match_trips(net, synthetic_csv(tmp_path / "t.csv"), time_window=("not a time", "2016-01-29 09:21:00"))


# ---------------------------------------------------------------------------------------- TLC, shipped files
def expected_prefilter_counts(path: Path, window: tuple[str, str] | None) -> dict[str, int]:
    """The non-spatial drop counts, computed independently with pandas."""
    df = pd.read_csv(path)
    pu = pd.to_datetime(df["tpep_pickup_datetime"], errors="coerce")
    do = pd.to_datetime(df["tpep_dropoff_datetime"], errors="coerce")
    alive = pd.Series(True, index=df.index)
    out = {}

    def step(name: str, bad: pd.Series) -> None:
        out[name] = int((bad & alive).sum())
        alive[bad] = False

    step("time missing or unreadable", pu.isna() | do.isna())
    if window:
        step("pickup outside the time window", ~pu.between(pd.Timestamp(window[0]), pd.Timestamp(window[1])))
    step("coordinates missing or unreadable", df[list(COORDS)].isna().any(axis=1))
    step("coordinates zero", (df[list(COORDS)] == 0).any(axis=1))
    step("duration <= 0", do <= pu)
    return out


@pytest.mark.parametrize(("name", "window"), [(TLC_HEAD, TLC_SLICE), (TLC_SAMPLE, None)], ids=["head-slice", "sample"])
def test_shipped_tlc_counts_and_tolerance(midtown: RoadNetwork, name: str, window: tuple[str, str] | None) -> None:
    """On the shipped files: every row accounted for, pre-filter counts as pandas finds them, every
    matched point within the tolerance of its edge, and canonical points on the matched positions."""
    trips = match_trips(midtown, DATA / name, time_window=window)
    rep = trips.report
    assert rep.rows == len(pd.read_csv(DATA / name, usecols=list(COLUMNS)))
    assert rep.kept + sum(n for _, n in rep.dropped) == rep.rows
    got = dict(rep.dropped)
    for reason, n in expected_prefilter_counts(DATA / name, window).items():
        assert got[reason] == n, reason
    assert rep.kept == len(trips) > 0
    for k in range(len(trips)):
        for edge, off, gap, xy, pt in (
            (trips.origin_edge[k], trips.origin_offset[k], trips.origin_gap_m[k], trips.origin_xy[k], trips.origin[k]),
            (trips.destination_edge[k], trips.destination_offset[k], trips.destination_gap_m[k],
             trips.destination_xy[k], trips.destination[k]),
        ):
            assert gap <= rep.tolerance_m
            assert np.hypot(*(shape_xy(midtown, int(edge), float(off)) - xy)) == pytest.approx(gap, abs=1e-6)
            assert pt == midtown.edge_point(int(edge), float(off))
        assert trips.origin[k] != trips.destination[k]
    assert np.all(np.diff(trips.times_s()) >= 0)


def test_matcher_agrees_with_brute_force(midtown: RoadNetwork) -> None:
    """The KD-tree matcher finds the same nearest distance as a scan of every edge segment."""
    matcher = EdgeMatcher(midtown)
    lo, hi = midtown.node_xy.min(axis=0), midtown.node_xy.max(axis=0)
    pts = np.random.default_rng(1).uniform(lo, hi, size=(400, 2))
    edge, off, gap = matcher.match(pts, 30.0)
    lines = edge_polylines(midtown)
    a = np.concatenate([ln[:-1] for ln in lines])
    b = np.concatenate([ln[1:] for ln in lines])
    d = b - a
    sq = np.einsum("ij,ij->i", d, d)
    for k, p in enumerate(pts):
        t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.where(sq > 0, sq, 1), 0, 1)
        best = np.hypot(*(a + d * t[:, None] - p).T).min()
        if best <= 30.0:
            assert edge[k] >= 0 and gap[k] == pytest.approx(best, abs=1e-9)
        else:
            assert edge[k] == -1
    assert (edge >= 0).sum() > 100 and (edge < 0).sum() > 10


def test_replay_uses_real_timestamps(midtown: RoadNetwork) -> None:
    """Replay keeps the real pickup times, shifted to start at 0, and cuts at the horizon."""
    trips = match_trips(midtown, DATA / TLC_HEAD, time_window=TLC_SLICE)
    req = replay_requests(trips)
    raw = pd.read_csv(DATA / TLC_HEAD)
    real = pd.to_datetime(raw.loc[list(req.meta["tlc_row"]), "tpep_pickup_datetime"]).to_numpy()
    assert np.allclose(req.time, (real - real[0]) / np.timedelta64(1, "s"))
    assert req.time[0] == 0.0 and len(req) == len(trips)
    assert req.origin == trips.origin and req.destination == trips.destination
    short = replay_requests(trips, until_s=60.0)
    assert 0 < len(short) < len(req) and short.time[-1] <= 60.0


def test_replay_rate_is_measured_over_the_slice(midtown: RoadNetwork) -> None:
    """The measured rate is kept trips over the observed period of the whole slice."""
    trips = match_trips(midtown, DATA / TLC_HEAD, time_window=TLC_SLICE)
    raw = pd.read_csv(DATA / TLC_HEAD)
    pu = pd.to_datetime(raw["tpep_pickup_datetime"])
    in_slice = pu[pu.between(pd.Timestamp(TLC_SLICE[0]), pd.Timestamp(TLC_SLICE[1]))]
    span_min = (in_slice.max() - in_slice.min()).total_seconds() / 60.0
    n = len(in_slice)
    assert trips.measured_rate_per_min() == pytest.approx(len(trips) * (n - 1) / n / span_min)


def test_resample_draws_real_pairs_at_the_rate(midtown: RoadNetwork) -> None:
    """Resampled requests carry real O-D pairs, at Poisson times of the requested rate, seeded."""
    trips = match_trips(midtown, DATA / TLC_SAMPLE)
    pairs = set(zip(trips.origin, trips.destination, strict=True))
    req = resample_requests(trips, 16.0, 4 * 3600.0, np.random.default_rng([0, 2]))
    assert all((o, r) in pairs for o, r in zip(req.origin, req.destination, strict=True))
    assert abs(len(req) - 16 * 240) < 4 * np.sqrt(16 * 240)
    again = resample_requests(trips, 16.0, 4 * 3600.0, np.random.default_rng([0, 2]))
    assert np.array_equal(req.time, again.time) and req.origin == again.origin
    assert req.meta["mode"] == "resample" and req.meta["pairs"] == len(trips)


def test_tlc_demand_mode_rule(midtown: RoadNetwork) -> None:
    """Short runs replay, long runs resample, a rate override resamples, and bad mode requests fail."""
    replay = match_trips(midtown, DATA / TLC_HEAD, time_window=TLC_SLICE)
    pairs = match_trips(midtown, DATA / TLC_SAMPLE)
    dem = TlcDemand(rate_per_min=replay.measured_rate_per_min(), replay=replay, pairs=pairs)
    span = dem.replay_span_s
    assert dem.choose(span, None, None) == "replay"
    assert dem.choose(span + 1.0, None, None) == "resample"
    assert dem.choose(10.0, 16.0, None) == "resample"
    assert dem.choose(4 * 3600.0, None, "replay") == "replay"
    with pytest.raises(InputError, match="rate needs 'resample'"):
        dem.choose(10.0, 16.0, "replay")
    with pytest.raises(InputError, match="poisson"):
        dem.choose(10.0, None, "poisson")
    prefer = TlcDemand(rate_per_min=1.0, replay=replay, pairs=pairs, prefer_replay=True)
    assert prefer.choose(1e5, None, None) == "replay"
    long = dem.requests(midtown, np.random.default_rng(0), until_s=3600.0)
    assert long.meta["mode"] == "resample" and long.meta["rate_per_min"] == pytest.approx(dem.rate_per_min)
