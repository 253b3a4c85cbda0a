"""TLC trip files of every kind (Parquet and CSV) over the shipped midtown network, placed by a zone file.

The Parquet files are written with the TLC's own schemas (column names and Arrow types of the TLC's
Parquet releases, https://www.nyc.gov/site/tlc/about/tlc-trip-record-data.page, data dictionaries);
the zone files are rectangles drawn in midtown's planar frame and written in EPSG:4326 and EPSG:2263
(the CRS of the TLC's own taxi_zones.shp).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.support.paths import ROOT

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
gpd = pytest.importorskip("geopandas")
shapely = pytest.importorskip("shapely")

from rsopt.core.errors import InputError  # noqa: E402
from rsopt.core.network import RoadNetwork  # noqa: E402
from rsopt.engines.sumo.netfile import read_sumo_network  # noqa: E402
from rsopt.instances.matching import EdgeMatcher  # noqa: E402
from rsopt.instances.registry import DATA, MIDTOWN_NET  # noqa: E402
from rsopt.instances.tlc import match_trips, project  # noqa: E402
from rsopt.instances.zones import read_zones  # noqa: E402

TS = pa.timestamp("us")

#: The TLC's Parquet schemas (the columns this reader does not use are kept, with their types).
YELLOW_COORDS = [("VendorID", pa.int64()), ("tpep_pickup_datetime", TS), ("tpep_dropoff_datetime", TS),
                 ("passenger_count", pa.int64()), ("trip_distance", pa.float64()),
                 ("pickup_longitude", pa.float64()), ("pickup_latitude", pa.float64()),
                 ("RatecodeID", pa.int64()), ("store_and_fwd_flag", pa.string()),
                 ("dropoff_longitude", pa.float64()), ("dropoff_latitude", pa.float64()),
                 ("payment_type", pa.int64()), ("fare_amount", pa.float64()), ("total_amount", pa.float64())]
YELLOW_ZONES = [("VendorID", pa.int32()), ("tpep_pickup_datetime", TS), ("tpep_dropoff_datetime", TS),
                ("passenger_count", pa.int64()), ("trip_distance", pa.float64()), ("RatecodeID", pa.int64()),
                ("store_and_fwd_flag", pa.string()), ("PULocationID", pa.int32()), ("DOLocationID", pa.int32()),
                ("payment_type", pa.int64()), ("fare_amount", pa.float64()), ("total_amount", pa.float64()),
                ("congestion_surcharge", pa.float64()), ("Airport_fee", pa.float64())]
GREEN = [("VendorID", pa.int32()), ("lpep_pickup_datetime", TS), ("lpep_dropoff_datetime", TS),
         ("store_and_fwd_flag", pa.string()), ("RatecodeID", pa.int64()), ("PULocationID", pa.int32()),
         ("DOLocationID", pa.int32()), ("passenger_count", pa.int64()), ("trip_distance", pa.float64()),
         ("fare_amount", pa.float64()), ("total_amount", pa.float64()), ("payment_type", pa.int64()),
         ("trip_type", pa.int64())]
FHV = [("dispatching_base_num", pa.string()), ("pickup_datetime", TS), ("dropOff_datetime", TS),
       ("PUlocationID", pa.float64()), ("DOlocationID", pa.float64()), ("SR_Flag", pa.float64()),
       ("Affiliated_base_number", pa.string())]
FHVHV = [("hvfhs_license_num", pa.string()), ("dispatching_base_num", pa.string()),
         ("originating_base_num", pa.string()), ("request_datetime", TS), ("on_scene_datetime", TS),
         ("pickup_datetime", TS), ("dropoff_datetime", TS), ("PULocationID", pa.int32()),
         ("DOLocationID", pa.int32()), ("trip_miles", pa.float64()), ("trip_time", pa.int64()),
         ("base_passenger_fare", pa.float64()), ("tips", pa.float64()), ("driver_pay", pa.float64()),
         ("shared_request_flag", pa.string()), ("shared_match_flag", pa.string()),
         ("access_a_ride_flag", pa.string()), ("wav_request_flag", pa.string()), ("wav_match_flag", pa.string())]

#: Zones as rectangles (x0, y0, x1, y1) in midtown's planar meters: 1-4 cover the drivable network,
#: 5 lies 8 km away; 6 (a small square between streets) is found by :func:`_roadless_square`.
RECTS = {1: (100.0, 500.0, 1300.0, 1300.0), 2: (1300.0, 500.0, 2600.0, 1300.0),
         3: (100.0, 1300.0, 1300.0, 2100.0), 4: (1300.0, 1300.0, 2600.0, 2100.0),
         5: (10000.0, 10000.0, 11000.0, 11000.0)}
T0 = pd.Timestamp("2016-07-01 08:00:00")


@pytest.fixture(scope="module")
def midtown() -> RoadNetwork:
    return read_sumo_network(DATA / MIDTOWN_NET, name="nyc-midtown")


def _lonlat(net: RoadNetwork, xy: np.ndarray) -> np.ndarray:
    """Midtown planar meters to longitude/latitude (the inverse of :func:`rsopt.instances.tlc.project`)."""
    from pyproj import Transformer

    assert net.geo is not None
    tr = Transformer.from_crs(net.geo.proj_params, "EPSG:4326", always_xy=True)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    lon, lat = tr.transform(xy[:, 0] - net.geo.net_offset[0], xy[:, 1] - net.geo.net_offset[1])
    out = np.column_stack([lon, lat])
    assert np.allclose(project(net, out[:, 0], out[:, 1]), xy, atol=1e-6)
    return out


def _roadless_square(net: RoadNetwork) -> tuple[float, float, float, float]:
    """A 10 m square inside the network's area, 40 m or more from every edge."""
    m = EdgeMatcher(net)
    for x in np.arange(400.0, 2400.0, 7.0):
        for y in np.arange(700.0, 1900.0, 7.0):
            c = np.array([[x, y]])
            if m.inside(c, -50.0)[0] and m.match(c, 40.0)[0][0] < 0:
                return (x - 5, y - 5, x + 5, y + 5)
    raise AssertionError("no block interior found")


def _zone_frame(net: RoadNetwork) -> gpd.GeoDataFrame:
    rects = dict(RECTS) | {6: _roadless_square(net)}
    polys = []
    for x0, y0, x1, y1 in rects.values():
        ring = _lonlat(net, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))
        polys.append(shapely.Polygon(ring))
    return gpd.GeoDataFrame({"OBJECTID": list(rects), "LocationID": list(rects), "zone": [f"z{k}" for k in rects],
                             "borough": "Manhattan"}, geometry=polys, crs="EPSG:4326")


@pytest.fixture(scope="module")
def zone_files(midtown: RoadNetwork, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("zones")
    gdf = _zone_frame(midtown)
    files = {"4326": d / "zones.geojson", "2263": d / "zones_2263.geojson", "noid": d / "noid.geojson",
             "nocrs": d / "nocrs.shp"}
    gdf.to_file(files["4326"], driver="GeoJSON", engine="pyogrio")
    gdf.to_crs("EPSG:2263").to_file(files["2263"], driver="GeoJSON", engine="pyogrio")
    gdf.drop(columns=["LocationID"]).to_file(files["noid"], driver="GeoJSON", engine="pyogrio")
    gdf.to_crs("EPSG:2263").to_file(files["nocrs"], engine="pyogrio")
    files["nocrs"].with_suffix(".prj").unlink()
    return files


def _write(path: Path, schema: list[tuple[str, object]], data: dict[str, object], row_group: int = 64) -> Path:
    n = len(next(iter(data.values())))  # type: ignore[arg-type]
    cols = {}
    for name, typ in schema:
        if name in data:
            cols[name] = pa.array(data[name], type=typ)
        elif pa.types.is_string(typ):
            cols[name] = pa.array(["N"] * n, type=typ)
        else:
            cols[name] = pa.array(np.ones(n), type=pa.float64()).cast(typ)
    pq.write_table(pa.table(cols), path, row_group_size=row_group)
    return path


def _zone_trips(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Request, pickup, drop-off times a minute apart (sorted), zones mostly 1-4, a few unknown or outside."""
    req = T0 + pd.to_timedelta(np.arange(n) * 60, unit="s")
    wait = rng.integers(60, 600, n)
    ride = rng.integers(120, 1800, n)
    zones = np.array([1, 2, 3, 4, 1, 2, 3, 4, 5, 264, 6, 77])
    pu_zone = zones[np.arange(n) % len(zones)]
    do_zone = zones[(np.arange(n) * 5 + 1) % len(zones)]
    pickup = req + pd.to_timedelta(wait, unit="s")
    return {"request": req.to_numpy(), "on_scene": (req + pd.to_timedelta(wait - 30, unit="s")).to_numpy(),
            "pickup": pickup.to_numpy(), "dropoff": (pickup + pd.to_timedelta(ride, unit="s")).to_numpy(),
            "pu": pu_zone, "do": do_zone, "wait": wait, "ride": ride}


def _fhvhv(path: Path, n: int = 240, *, drop: str | None = None) -> Path:
    t = _zone_trips(n, np.random.default_rng(3))
    data = {"hvfhs_license_num": np.where(np.arange(n) % 2, "HV0003", "HV0005"),
            "request_datetime": t["request"], "on_scene_datetime": t["on_scene"], "pickup_datetime": t["pickup"],
            "dropoff_datetime": t["dropoff"], "PULocationID": t["pu"], "DOLocationID": t["do"],
            "trip_time": t["ride"], "shared_request_flag": np.where(np.arange(n) % 5 == 0, "Y", "N"),
            "shared_match_flag": np.full(n, "N")}
    schema = [c for c in FHVHV if c[0] != drop]
    return _write(path, schema, {k: v for k, v in data.items() if k != drop})


# ---------------------------------------------------------------------------------------- zones
def test_zone_file_in_either_crs_maps_the_same_edges(midtown: RoadNetwork, zone_files: dict[str, Path]) -> None:
    """The same rectangles in EPSG:4326 and EPSG:2263 map to the same edges; every zone is counted."""
    a = read_zones(zone_files["4326"], midtown)
    b = read_zones(zone_files["2263"], midtown)
    assert gpd.read_file(zone_files["2263"]).crs.to_epsg() == 2263
    for z in (1, 2, 3, 4):
        assert a.status[z] == b.status[z] == "mapped"
        assert np.array_equal(a.edges[z], b.edges[z])
    assert a.status[5] == "outside the network area"
    assert a.status[6] == "without a road of the network"
    assert a.status[264] == a.status[265] == "unknown (264, 265)"
    assert dict(a.counts) == {"zones in the file": 6, "unknown (264, 265)": 0, "outside the network area": 1,
                              "without a road of the network": 1, "mapped": 4}
    covered = np.concatenate([a.edges[z] for z in (1, 2, 3, 4)])
    assert len(np.unique(covered)) == len(covered) > 0.9 * midtown.n_edges


# ---------------------------------------------------------------------------------------- kinds
def test_yellow_of_both_eras_and_green_give_trips(midtown: RoadNetwork, zone_files: dict[str, Path],
                                                  tmp_path: Path) -> None:
    """Yellow with coordinates (to mid-2016) and with zones, and green with zones, in Parquet and CSV."""
    rng = np.random.default_rng(1)
    n = 60
    mids = np.array([[0.0, 0.0]] * n)
    edges = rng.choice(midtown.n_edges, size=(n, 2))
    from rsopt.instances.matching import shape_xy

    pts = [np.array([shape_xy(midtown, int(e), float(midtown.edge_length[e]) / 2) for e in edges[:, k]])
           for k in (0, 1)]
    o, d = _lonlat(midtown, pts[0]), _lonlat(midtown, pts[1])
    del mids
    t = _zone_trips(n, rng)
    coords = {"tpep_pickup_datetime": t["pickup"], "tpep_dropoff_datetime": t["dropoff"],
              "pickup_longitude": o[:, 0], "pickup_latitude": o[:, 1],
              "dropoff_longitude": d[:, 0], "dropoff_latitude": d[:, 1]}
    y16 = _write(tmp_path / "yellow_tripdata_2016-01.parquet", YELLOW_COORDS, coords)
    trips = match_trips(midtown, y16)
    assert trips.kind == "yellow" and trips.report.where == "coordinates"
    assert len(trips) >= n - 2 and np.nanmax(trips.origin_gap_m) < 1e-6
    assert trips.observed_wait_s is None and trips.observed_ride_s is None
    # The same rows as CSV (the TLC's 2016 CSV text) give the same trips.
    csv = tmp_path / "yellow_tripdata_2016-01.csv"
    pq.read_table(y16).to_pandas().to_csv(csv, index=False, date_format="%Y-%m-%d %H:%M:%S")
    again = match_trips(midtown, csv)
    assert again.origin == trips.origin and np.array_equal(again.row, trips.row)

    zoned = {"tpep_pickup_datetime": t["pickup"], "tpep_dropoff_datetime": t["dropoff"],
             "PULocationID": t["pu"], "DOLocationID": t["do"]}
    y23 = _write(tmp_path / "yellow_tripdata_2023-01.parquet", YELLOW_ZONES, zoned)
    green = _write(tmp_path / "green_tripdata_2023-01.parquet", GREEN,
                   {"lpep_pickup_datetime": t["pickup"], "lpep_dropoff_datetime": t["dropoff"],
                    "PULocationID": t["pu"], "DOLocationID": t["do"]})
    for path, kind in ((y23, "yellow"), (green, "green")):
        got = match_trips(midtown, path, zones=zone_files["4326"])
        assert got.kind == kind and got.report.where == "zones" and len(got) > 0
        ok = np.isin(t["pu"], [1, 2, 3, 4]) & np.isin(t["do"], [1, 2, 3, 4])
        assert set(got.row) <= set(np.flatnonzero(ok)) and len(got) >= ok.sum() - 2
        drops = dict(got.report.dropped)
        assert drops["zone unknown (264, 265)"] == int(np.sum((t["pu"] == 264) | (t["do"] == 264)))
        assert drops["zone not in the zone file"] > 0 and drops["outside the network area"] > 0
        assert drops["pickup zone without a road of the network"] + drops[
            "drop-off zone without a road of the network"] > 0
        assert "pickup before the request" not in drops
        zm = read_zones(zone_files["4326"], midtown)
        for k in range(len(got)):  # random-edge: an edge midpoint inside the trip's zone
            assert got.origin_edge[k] in zm.edges[int(got.origin_zone[k])]
            assert got.origin_offset[k] == pytest.approx(midtown.edge_length[got.origin_edge[k]] / 2)
        with pytest.raises(InputError, match="pass a zone file"):
            match_trips(midtown, path)
    # The same trips, seeded: the same points; another seed moves some; centroid puts a zone on one point.
    a = match_trips(midtown, y23, zones=zone_files["4326"], zone_seed=0)
    b = match_trips(midtown, y23, zones=zone_files["2263"], zone_seed=0)
    c = match_trips(midtown, y23, zones=zone_files["4326"], zone_seed=1)
    assert a.origin == b.origin and a.origin != c.origin
    cen = match_trips(midtown, y23, zones=zone_files["4326"], zone_rule="centroid")
    assert len({p for p, z in zip(cen.origin, cen.origin_zone, strict=True) if z == 1}) == 1
    fhv = _write(tmp_path / "fhv_tripdata_2023-01.parquet", FHV,
                 {"pickup_datetime": t["pickup"], "dropOff_datetime": t["dropoff"],
                  "PUlocationID": t["pu"].astype(float), "DOlocationID": t["do"].astype(float)})
    assert match_trips(midtown, fhv, zones=zone_files["4326"]).kind == "fhv"


def test_fhvhv_keeps_request_time_and_observed_waits(midtown: RoadNetwork, zone_files: dict[str, Path],
                                                    tmp_path: Path) -> None:
    """fhvhv: the request time is the trip's time; wait and ride are observed per trip; the window is on requests."""
    path = _fhvhv(tmp_path / "fhvhv_tripdata_2023-01.parquet")
    full = _zone_trips(240, np.random.default_rng(3))
    trips = match_trips(midtown, path, zones=zone_files["4326"], kind="fhvhv")
    rows = trips.row
    assert trips.kind == "fhvhv"
    assert np.array_equal(trips.pickup_time, full["request"][rows].astype("datetime64[s]"))
    assert np.array_equal(trips.observed_wait_s, full["wait"][rows].astype(float))
    assert np.array_equal(trips.observed_ride_s, full["ride"][rows].astype(float))
    assert np.array_equal(trips.observed_on_scene_wait_s, full["wait"][rows] - 30.0)
    assert set(trips.license) == {"HV0003", "HV0005"}
    assert np.array_equal(trips.shared_request, rows % 5 == 0)
    assert trips.times_s()[0] == 0.0 and np.all(np.diff(trips.times_s()) >= 0)
    # A window of 30 requests (one an minute): only their rows, counted as outside for the others.
    win = match_trips(midtown, path, zones=zone_files["4326"], time_window=("2016-07-01 09:00:00",
                                                                            "2016-07-01 09:29:59"))
    assert win.report.observed_rows == 30 and set(win.row) <= set(range(60, 90))
    assert dict(win.report.dropped)["pickup outside the time window"] == 210
    assert win.report.rows == 240 and win.report.as_dict()["zones"]["rule"] == "random-edge"


# ---------------------------------------------------------------------------------------- bad input
def test_each_bad_input_is_one_line(midtown: RoadNetwork, zone_files: dict[str, Path], tmp_path: Path) -> None:
    """Missing column, another kind than said, zone file without LocationID or CRS, an empty window."""
    zones = zone_files["4326"]
    cases = [
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "noreq.parquet", drop="request_datetime"), zones=zones),
         r"'.*noreq\.parquet'.*missing column\(s\) request_datetime of kind fhvhv"),
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "hv.parquet"), zones=zones, kind="fhv"),
         r"'.*hv\.parquet'.*kind fhv said, but its columns are of kind fhvhv"),
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "hv2.parquet"), zones=zone_files["noid"]),
         r"zone file '.*noid\.geojson'.*no LocationID column"),
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "hv3.parquet"), zones=zone_files["nocrs"]),
         r"zone file '.*nocrs\.shp'.*no coordinate reference system"),
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "hv4.parquet"), zones=zones,
                             time_window=("2017-01-01 00:00:00", "2017-01-02 00:00:00")),
         r"'.*hv4\.parquet'.*no trip in the time window 2017-01-01 00:00:00 to 2017-01-02 00:00:00 "
         r"\(its request times run from 2016-07-01 08:00:00 to 2016-07-01 11:59:00\)"),
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "hv5.parquet"), zones=zones, kind="taxi"),
         r"trips kind 'taxi'"),
        (lambda: match_trips(midtown, _fhvhv(tmp_path / "hv6.parquet"), zones=zones, zone_rule="nearest"),
         r"zone rule 'nearest'"),
    ]
    broken = tmp_path / "broken.parquet"
    broken.write_bytes(b"PAR1" + b"\0" * 40)
    cases.append((lambda: match_trips(midtown, broken), r"broken\.parquet.*not a readable Parquet file"))
    for call, pattern in cases:
        with pytest.raises(InputError, match=pattern) as err:
            call()
        assert "\n" not in str(err.value), str(err.value)


# ---------------------------------------------------------------------------------------- memory
_MEASURE = """
import json, resource, sys, time, tracemalloc
import pyarrow as pa
from rsopt.instances.registry import DATA, MIDTOWN_NET
from rsopt.instances.tlc import match_trips
from rsopt.instances.zones import read_zones
from rsopt.engines.sumo.netfile import read_sumo_network
net = read_sumo_network(DATA / MIDTOWN_NET, name="nyc-midtown")
zones = read_zones(sys.argv[2], net)
window = tuple(sys.argv[3].split("|")) if sys.argv[3] else None
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
pool0 = pa.default_memory_pool().max_memory()
t = time.perf_counter()
match_trips(net, sys.argv[1], zones=zones, time_window=window)
untraced = time.perf_counter() - t
rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
tracemalloc.start()
t = time.perf_counter()
trips = match_trips(net, sys.argv[1], zones=zones, time_window=window)
dt = time.perf_counter() - t
_, peak = tracemalloc.get_traced_memory()
print(json.dumps({"kept": len(trips), "observed": trips.report.observed_rows, "seconds": untraced,
                  "seconds_traced": dt, "rss_before_mb": rss0 / 1024, "rss_peak_growth_mb": (rss1 - rss0) / 1024,
                  "python_peak_mb": peak / 2**20, "arrow_pool_max_mb": pa.default_memory_pool().max_memory() / 2**20,
                  "arrow_pool_max_before_mb": pool0 / 2**20}))
"""


def _million(path: Path) -> Path:
    """1,000,000 fhvhv trips over 30 days (sorted by request, as the TLC's files are), in row groups of 100,000."""
    n = 1_000_000
    rng = np.random.default_rng(7)
    req = np.datetime64("2016-07-01T00:00:00", "s") + np.sort(rng.integers(0, 30 * 86400, n)).astype("timedelta64[s]")
    wait = rng.integers(60, 600, n).astype("timedelta64[s]")
    ride = rng.integers(120, 1800, n).astype("timedelta64[s]")
    zones = np.array([1, 2, 3, 4, 5, 264, 6, 77])
    cols = {
        "hvfhs_license_num": pa.array(np.where(rng.random(n) < 0.7, "HV0003", "HV0005")).dictionary_encode(),
        "request_datetime": pa.array(req.astype("datetime64[us]"), type=TS),
        "on_scene_datetime": pa.array((req + wait - np.timedelta64(30, "s")).astype("datetime64[us]"), type=TS),
        "pickup_datetime": pa.array((req + wait).astype("datetime64[us]"), type=TS),
        "dropoff_datetime": pa.array((req + wait + ride).astype("datetime64[us]"), type=TS),
        "PULocationID": pa.array(zones[rng.integers(0, len(zones), n)], type=pa.int32()),
        "DOLocationID": pa.array(zones[rng.integers(0, len(zones), n)], type=pa.int32()),
        "trip_miles": pa.array(rng.random(n) * 5), "trip_time": pa.array(ride.astype(np.int64)),
        "shared_request_flag": pa.array(np.where(rng.random(n) < 0.05, "Y", "N")).dictionary_encode(),
        "shared_match_flag": pa.array(np.full(n, "N")).dictionary_encode(),
    }
    pq.write_table(pa.table(cols), path, row_group_size=100_000)
    return path


def _measure(path: Path, zones: Path, window: str, label: str) -> dict[str, float]:
    """Read ``path`` in a fresh process and return what it measured (see :data:`_MEASURE`)."""
    t = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _MEASURE, str(path), str(zones), window],
                          cwd=ROOT, capture_output=True, text=True, check=True)
    out = json.loads(done.stdout) | {"wall_s": time.perf_counter() - t}
    print(f"fhvhv 1,000,000 rows, {label}: " + ", ".join(f"{k} {v:.3g}" for k, v in out.items()))
    return out


@pytest.fixture(scope="module")
def million(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _million(tmp_path_factory.mktemp("fhvhv") / "fhvhv_tripdata_2016-07.parquet")


def test_million_row_fhvhv_one_day_reports_its_peak_memory(zone_files: dict[str, Path], million: Path) -> None:
    """A one-day window of a 1,000,000-row month reads only the row groups its statistics allow.

    Peak memory is measured in a fresh process: Python allocations (tracemalloc), Arrow's memory pool
    (its allocations are not Python's) and the growth of the resident set's peak over the process's
    peak after reading the network and the zones.
    """
    day = _measure(million, zone_files["4326"], "2016-07-10 00:00:00|2016-07-10 23:59:59", "one day")
    assert 30_000 < day["observed"] < 37_000
    assert day["python_peak_mb"] < 50 and day["rss_peak_growth_mb"] < 100


@pytest.mark.slow
def test_million_row_fhvhv_whole_month_reports_its_peak_memory(zone_files: dict[str, Path], million: Path) -> None:
    """The whole month, no window: read in batches; what is held is the kept trips (about 250,000 here)."""
    month = _measure(million, zone_files["4326"], "", "whole month")
    assert month["observed"] == 1_000_000
    assert month["arrow_pool_max_mb"] - month["arrow_pool_max_before_mb"] < 200


# ---------------------------------------------------------------------------------------- the commands
def test_run_and_compare_read_fhvhv_with_zones(zone_files: dict[str, Path], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """`--trips FILE.parquet --zones FILE` in run and compare: the same instance, its reading in the run key only
    when it is not the default, and --zones without --trips is one line."""
    from rsopt.cli import main

    trips = _fhvhv(tmp_path / "hv.parquet")
    net = str(ROOT / "instances" / "data" / "midtown.net.xml.gz")
    common = ["--network", net, "--trips", str(trips), "--zones", str(zone_files["4326"]), "--rate", "3",
              "--end-time", "1500"]
    assert main(["run", *common, "--method", "gh", "--quiet", "--out", str(tmp_path / "r")]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["delivered"] > 0
    assert main(["compare", *common, "--zone-rule", "centroid", "--methods", "gh,nearest", "--seeds", "1",
                 "--quiet", "--out", str(tmp_path / "c")]) == 0
    runs = pd.read_csv(tmp_path / "c" / "runs.csv")
    assert (runs["status"] == "ok").all() and len(runs) == 2
    doc = json.loads((tmp_path / "c" / "sweep.json").read_text())
    assert doc["runs"][0]["files"]["reading"] == {"zone_rule": "centroid"}
    assert "--zone-rule centroid" in doc["runs"][0]["rerun"] and "--zones" in doc["runs"][0]["rerun"]
    capsys.readouterr()
    assert main(["run", "--instance", "grid-11", "--method", "gh", "--zones", str(zone_files["4326"]),
                 "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.strip() == "rsopt: error: --zones needs --trips (the trip file it reads)"


def test_compare_on_ride_hail_records_shows_the_operator(zone_files: dict[str, Path], tmp_path: Path) -> None:
    """A replay of fhvhv records: the operator's own waits and rides of the same cohort are a row `observed`,
    paired with the methods; its W is the mean of the records' pickup - request over the cohort."""
    from rsopt.cli import main

    trips = _fhvhv(tmp_path / "hv.parquet")
    net = str(ROOT / "instances" / "data" / "midtown.net.xml.gz")
    out = tmp_path / "c"
    assert main(["compare", "--network", net, "--trips", str(trips), "--zones", str(zone_files["4326"]),
                 "--methods", "gh,nearest", "--seeds", "1,2", "--window", "3600", "--quiet", "--out", str(out)]) == 0
    runs = pd.read_csv(out / "runs.csv")
    obs = runs[runs["variant"] == "observed"]
    assert len(obs) == 2 and (obs["status"] == "ok").all()
    gh = runs[runs["variant"] == "gh"].set_index("seed")
    assert (obs.set_index("seed")["cohort_size"] == gh["cohort_size"]).all()
    record = json.loads(next((out / "runs").glob("*-gh-s1-*.json")).read_text())
    p = pd.read_csv(next((out / "runs").glob("*-gh-s1-*.passengers.csv")))
    wait = np.asarray(_zone_trips(240, np.random.default_rng(3))["wait"], dtype=float)
    assert record["summary"]["observed"]["size"] == int(p["measured"].sum())
    assert obs["cohort_wait_min"].nunique() == 1  # a replay: the same requests, and operator, on every seed
    assert 0 < record["summary"]["observed"]["wait_min"] <= wait.max() / 60.0
    report = (out / "report.md").read_text()
    assert "`observed` is what the real operator did" in report and "| observed |" in report


@pytest.mark.parametrize("kind", ["yellow-2016", "yellow-2023", "green-2023"])
def test_each_kind_gives_a_run(kind: str, midtown: RoadNetwork, zone_files: dict[str, Path], tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt run --network --trips FILE.parquet [--zones]`: yellow of both eras and green each give a run."""
    from rsopt.cli import main

    rng = np.random.default_rng(2)
    t = _zone_trips(60, rng)
    if kind == "yellow-2016":
        from rsopt.instances.matching import shape_xy

        edges = rng.choice(midtown.n_edges, size=(60, 2))
        ends = [_lonlat(midtown, np.array([shape_xy(midtown, int(e), float(midtown.edge_length[e]) / 2)
                                          for e in edges[:, k]])) for k in (0, 1)]
        path = _write(tmp_path / "yellow.parquet", YELLOW_COORDS, {
            "tpep_pickup_datetime": t["pickup"], "tpep_dropoff_datetime": t["dropoff"],
            "pickup_longitude": ends[0][:, 0], "pickup_latitude": ends[0][:, 1],
            "dropoff_longitude": ends[1][:, 0], "dropoff_latitude": ends[1][:, 1]})
        zones: list[str] = []
    else:
        prefix = "tpep" if kind.startswith("yellow") else "lpep"
        path = _write(tmp_path / f"{kind}.parquet", YELLOW_ZONES if kind.startswith("yellow") else GREEN, {
            f"{prefix}_pickup_datetime": t["pickup"], f"{prefix}_dropoff_datetime": t["dropoff"],
            "PULocationID": t["pu"], "DOLocationID": t["do"]})
        zones = ["--zones", str(zone_files["4326"])]
    out = tmp_path / "run"
    assert main(["run", "--network", str(ROOT / "instances" / "data" / "midtown.net.xml.gz"), "--trips", str(path),
                 *zones, "--method", "gh", "--quiet", "--out", str(out)]) == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["delivered"] > 0 and "observed" not in summary


@pytest.mark.parametrize("case", ["missing-column", "other-kind", "zones-without-id", "zones-without-crs",
                                  "window-without-trips", "window-malformed"])
def test_a_bad_trips_input_is_one_line_exit_2_nothing_written(case: str, zone_files: dict[str, Path],
                                                              tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    from rsopt.cli import main

    trips = _fhvhv(tmp_path / "hv.parquet", drop="request_datetime" if case == "missing-column" else None)
    zones = zone_files["noid" if case == "zones-without-id" else "nocrs" if case == "zones-without-crs" else "4326"]
    extra = {"other-kind": ["--trips-kind", "yellow"],
             "window-without-trips": ["--trips-window", "2019-01-01 00:00:00,2019-01-02 00:00:00"],
             "window-malformed": ["--trips-window", "2019-01-01"]}.get(case, [])
    says = {"missing-column": "missing column(s) request_datetime", "other-kind": "kind yellow said",
            "zones-without-id": "LocationID", "zones-without-crs": "coordinate", "window-without-trips":
            "no trip in the time window", "window-malformed": "is not FIRST,LAST"}[case]
    out = tmp_path / "out"
    code = main(["run", "--network", str(ROOT / "instances" / "data" / "midtown.net.xml.gz"), "--trips", str(trips),
                 "--zones", str(zones), *extra, "--method", "gh", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("rsopt: error: ") and says in err[0], err
    assert not out.exists()
