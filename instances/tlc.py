"""NYC TLC trip records: read, clean, project, match to a road network, and report.

Files are Parquet or CSV (``.csv``, ``.csv.gz``) of any TLC kind, yellow, green, fhv or fhvhv
(:mod:`rsopt.instances.tlc_kinds`), read with pyarrow in batches of only the needed columns. Trips with
coordinates (yellow and green to mid-2016) are matched to the nearest edge position; trips with zones
are placed by a zone file (:mod:`rsopt.instances.zones`).

Every row of a file is accounted for: it is either kept (both ends placed on the network) or dropped
for the first of these reasons that applies, in this order (:data:`DROP_REASONS` for coordinates,
:data:`ZONE_DROP_REASONS` for zones; a CSV row with another number of fields than its header is
counted first, as :data:`BAD_FIELDS`, where there is one).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from rsopt.core.errors import InputError, file_trouble
from rsopt.core.network import Point, RoadNetwork
from rsopt.instances.matching import EdgeMatcher, shape_xy
from rsopt.instances.tlc_kinds import KNOWN_COLUMNS, Layout, layout
from rsopt.instances.zones import ZoneMap, read_zones

PICKUP_TIME = "tpep_pickup_datetime"
DROPOFF_TIME = "tpep_dropoff_datetime"
COORDS = ("pickup_longitude", "pickup_latitude", "dropoff_longitude", "dropoff_latitude")
COLUMNS = (PICKUP_TIME, DROPOFF_TIME, *COORDS)
TIME_FORMAT = "%Y-%m-%d %H:%M:%S"

#: Default matching tolerance (m): a street is 18-30 m wide in Manhattan and GPS fixes between tall
#: buildings are off by tens of meters; farther than this, the trip's street is most likely not in
#: the network (a footway, a street cut off at the border).
TOLERANCE_M = 30.0


DROP_REASONS = (
    "time missing or unreadable",
    "pickup outside the time window",
    "coordinates missing or unreadable",
    "coordinates zero",
    "duration <= 0",
    "outside the network area",
    "pickup farther than the tolerance from every edge",
    "drop-off farther than the tolerance from every edge",
    "origin and destination match the same point",
)

#: A CSV row with another number of fields than the header (counted first, and only where there is one).
BAD_FIELDS = "row with a wrong number of fields"
#: fhvhv only: a pickup recorded before its request.
PICKUP_BEFORE_REQUEST = "pickup before the request"

#: The reasons of files with zones instead of coordinates (fhvhv's request check only for fhvhv).
ZONE_DROP_REASONS = (
    "time missing or unreadable",
    "pickup outside the time window",
    "zone missing or unreadable",
    "zone unknown (264, 265)",
    "duration <= 0",
    PICKUP_BEFORE_REQUEST,
    "zone not in the zone file",
    "outside the network area",
    "pickup zone without a road of the network",
    "drop-off zone without a road of the network",
    "origin and destination match the same point",
)


@dataclass(frozen=True)
class MatchReport:
    """How many rows of a trip file were kept and how many dropped, for each reason."""

    source: str
    rows: int
    kept: int
    dropped: tuple[tuple[str, int], ...]
    tolerance_m: float
    time_window: tuple[str, str] | None = None
    observed_rows: int = 0
    observed_span_s: float = 0.0
    kind: str = "yellow"
    where: str = "coordinates"
    zones: dict[str, object] | None = None

    def __post_init__(self) -> None:
        if self.kept + sum(n for _, n in self.dropped) != self.rows:
            raise ValueError(f"match report of {self.source}: kept + dropped != rows")

    def measured_rate_per_min(self) -> float:
        """The rate of kept trips, per minute, over the observed period.

        All ``N`` rows with a readable pickup time (in the time window) observe a city-wide arrival
        process; its rate is ``(N - 1) / span`` (the span is fixed by the first and last of them), and a
        fraction ``kept / N`` of those arrivals are usable trips. Measuring over the whole file's span,
        not the kept trips' own, keeps a handful of kept trips from setting the period.
        """
        n = self.observed_rows
        if n < 2 or self.observed_span_s <= 0:
            raise InputError(f"trips {self.source}: fewer than two distinct pickup times, no rate to measure "
                             "(pass --rate to resample the trips' pairs at a rate of your choice)")
        return self.kept * (n - 1) / n / (self.observed_span_s / 60.0)

    def as_dict(self) -> dict[str, object]:
        return {
            "source": self.source,
            "rows": self.rows,
            "kept": self.kept,
            "dropped": dict(self.dropped),
            "tolerance_m": self.tolerance_m,
            "time_window": list(self.time_window) if self.time_window else None,
            "observed_rows": self.observed_rows,
            "observed_span_s": self.observed_span_s,
            "kind": self.kind,
            "where": self.where,
            "zones": self.zones,
        }


@dataclass(frozen=True, eq=False)
class TlcTrips:
    """Trips matched to a network, in pickup-time order (ties by file row).

    Attributes
    ----------
    pickup_time, dropoff_time
        Timestamps, ``datetime64[s]``.
    origin, destination
        Matched points (canonical: an end of an edge is its junction).
    origin_edge, origin_offset, destination_edge, destination_offset
        The matched edge position before canonicalization.
    origin_gap_m, destination_gap_m
        Distance from the projected coordinate to the matched edge position (NaN for zone trips).
    origin_xy, destination_xy
        Projected coordinates (the network's planar meters); for zone trips, the placed points.
    row
        Row of each trip in the file (0-based, header excluded): the external id.
    report
        What was kept and dropped.
    kind
        The file's TLC kind: ``yellow``, ``green``, ``fhv`` or ``fhvhv``.
    origin_zone, destination_zone
        The TLC zones (``PULocationID``, ``DOLocationID``) of zone trips, ``None`` for coordinates.
    observed_pickup_time
        fhvhv only (``None`` otherwise): the pickup, while ``pickup_time`` holds the request
        (``request_datetime``), the time a request enters a simulation.
    observed_wait_s
        fhvhv only: ``pickup_datetime - request_datetime``, the rider's observed wait. The pickup, not
        ``on_scene_datetime``: the simulator's wait ends when the rider boards, and the TLC records
        ``on_scene_datetime`` for some operators only (null elsewhere); the on-scene wait is kept too,
        as ``observed_on_scene_wait_s`` (NaN where null), and the difference is the time at the curb.
    observed_ride_s
        fhvhv only: ``dropoff_datetime - pickup_datetime``, the observed ride.
    license, shared_request, shared_match
        fhvhv only: ``hvfhs_license_num`` (HV0002 Juno, HV0003 Uber, HV0004 Via, HV0005 Lyft) and the
        ``shared_request_flag`` / ``shared_match_flag`` as booleans, where the file has them.
    """

    pickup_time: np.ndarray
    dropoff_time: np.ndarray
    origin: tuple[Point, ...]
    destination: tuple[Point, ...]
    origin_edge: np.ndarray
    origin_offset: np.ndarray
    destination_edge: np.ndarray
    destination_offset: np.ndarray
    origin_gap_m: np.ndarray
    destination_gap_m: np.ndarray
    origin_xy: np.ndarray
    destination_xy: np.ndarray
    row: np.ndarray
    report: MatchReport
    kind: str = "yellow"
    origin_zone: np.ndarray | None = None
    destination_zone: np.ndarray | None = None
    observed_pickup_time: np.ndarray | None = None
    observed_wait_s: np.ndarray | None = None
    observed_ride_s: np.ndarray | None = None
    observed_on_scene_wait_s: np.ndarray | None = None
    license: np.ndarray | None = None
    shared_request: np.ndarray | None = None
    shared_match: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.row)
        if not all(len(a) == n for a in (self.pickup_time, self.dropoff_time, self.origin, self.destination,
                                          self.origin_gap_m, self.destination_gap_m)):
            raise ValueError("TlcTrips: arrays differ in length")

    def __len__(self) -> int:
        return len(self.row)

    @property
    def source(self) -> str:
        return self.report.source

    def times_s(self) -> np.ndarray:
        """Pickup (request) times in seconds, shifted so that the first is 0."""
        if len(self) == 0:
            return np.zeros(0)
        t = self.pickup_time.astype("datetime64[s]").astype(np.int64)
        return (t - t[0]).astype(np.float64)

    def measured_rate_per_min(self) -> float:
        """See :meth:`MatchReport.measured_rate_per_min`."""
        return self.report.measured_rate_per_min()


# ---------------------------------------------------------------------------------------- geometry
def _separator(head: pd.DataFrame) -> str:
    """The field separator: ``,`` unless the header read with commas is one column split by ``;`` or a tab."""
    if len(head.columns) == 1:
        name = str(head.columns[0])
        for sep in (";", "\t", "|"):
            if any(c in name.split(sep) for c in COLUMNS) or any(c.lower() in KNOWN_COLUMNS for c in name.split(sep)):
                return sep
    return ","


def _parse_times(text: pd.Series) -> pd.Series:
    """TLC timestamps ``YYYY-MM-DD HH:MM:SS``; ISO 8601's ``T`` between date and time is read too."""
    return pd.to_datetime(text.str.replace("T", " ", n=1, regex=False), format=TIME_FORMAT, errors="coerce")


#: What a user can do when most rows were dropped for a reason, added to the error.
_HINTS = {
    DROP_REASONS[0]: "; expected YYYY-MM-DD HH:MM:SS (e.g. 2016-01-29 09:18:19) in every row",
    DROP_REASONS[2]: "; expected finite decimal degrees (e.g. -73.99, 40.75) in every row",
}


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0][:160] if text else "") or type(exc).__name__


def project(network: RoadNetwork, lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """Longitude/latitude to the network's planar meters: its own projection plus its net offset."""
    if network.geo is None:
        raise InputError(f"network {network.name!r}: no geo-reference, cannot place longitude/latitude")
    from pyproj import Transformer  # deferred: only TLC matching needs it
    from pyproj.exceptions import CRSError

    try:
        tr = Transformer.from_crs("EPSG:4326", network.geo.proj_params, always_xy=True)
    except CRSError as exc:
        raise InputError(f"network {network.name!r}: projection {network.geo.proj_params!r} unusable "
                         f"({_short(exc)})") from None
    x, y = tr.transform(np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64))
    return np.column_stack([np.asarray(x) + network.geo.net_offset[0], np.asarray(y) + network.geo.net_offset[1]])


def _is_parquet(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(4) == b"PAR1"
    except OSError:
        return False


def _window(time_window: tuple[str, str] | None) -> tuple[np.datetime64, np.datetime64] | None:
    if time_window is None:
        return None
    try:
        lo, hi = (np.datetime64(pd.Timestamp(s).to_datetime64(), "s") for s in time_window)
    except (TypeError, ValueError):
        raise InputError(f"time window {time_window!r}: not two timestamps YYYY-MM-DD HH:MM:SS") from None
    return lo, hi


def _header(path: Path, kind: str | None) -> tuple[Layout, str | None]:
    """The file's layout and, for a CSV, its separator (``None`` for Parquet)."""
    if _is_parquet(path):
        import pyarrow.parquet as pq

        try:
            names = pq.read_schema(path).names
        except Exception as exc:  # ArrowInvalid, OSError, ...
            raise InputError(f"trips file {str(path)!r}: not a readable Parquet file ({_short(exc)})") from None
        return layout(names, str(path), kind), None
    try:
        head = pd.read_csv(path, nrows=0)
        sep = _separator(head)
        if sep != ",":
            head = pd.read_csv(path, nrows=0, sep=sep)
    except Exception as exc:  # pandas raises many types (ParserError, UnicodeDecodeError, BadGzipFile, ...)
        raise InputError(f"trips file {str(path)!r}: not a readable CSV ({_short(exc)})") from None
    return layout([str(c) for c in head.columns], str(path), kind), sep


@dataclass
class _Scan:
    """What a read saw beyond the batches it yields: rows, and rows counted without being yielded."""

    rows: int = 0
    bad_fields: int = 0
    time_missing: int = 0  # in row groups skipped by the window (read for their time columns only)
    outside: int = 0
    first: np.datetime64 | None = None  # earliest and latest readable request time of the whole file
    last: np.datetime64 | None = None

    def seen(self, t: np.ndarray) -> None:
        t = t[~np.isnat(t)]
        if len(t):
            lo, hi = t.min(), t.max()
            self.first = lo if self.first is None else min(self.first, lo)
            self.last = hi if self.last is None else max(self.last, hi)


def _times(col: object, source: str, name: str) -> np.ndarray:
    """A time column (Arrow array) as ``datetime64[s]``, NaT where null or unreadable."""
    import pyarrow as pa
    import pyarrow.compute as pc

    typ = col.type  # type: ignore[attr-defined]
    if pa.types.is_timestamp(typ):
        return np.asarray(pc.cast(col, pa.timestamp("s", typ.tz), safe=False).to_numpy(zero_copy_only=False),
                          dtype="datetime64[s]")
    if pa.types.is_string(typ) or pa.types.is_large_string(typ) or pa.types.is_dictionary(typ):
        text = pd.Series(col.to_pylist(), dtype="string")  # type: ignore[attr-defined]
        return _parse_times(text).to_numpy(dtype="datetime64[s]")
    if pa.types.is_date(typ):
        return np.asarray(pc.cast(col, pa.timestamp("s")).to_numpy(zero_copy_only=False), dtype="datetime64[s]")
    raise InputError(f"trips file {source!r}: column {name} is of type {typ}, not a timestamp")


def _numbers(col: object) -> np.ndarray:
    """A numeric column (Arrow array; strings parsed as today's CSV reader does) as float64, NaN where unreadable."""
    import pyarrow as pa

    typ = col.type  # type: ignore[attr-defined]
    if pa.types.is_integer(typ) or pa.types.is_floating(typ) or pa.types.is_decimal(typ):
        return np.asarray(col.cast(pa.float64()).to_numpy(zero_copy_only=False), dtype=np.float64)  # type: ignore[attr-defined]
    if pa.types.is_dictionary(typ):
        col = col.cast(typ.value_type)  # type: ignore[attr-defined]
    text = pd.Series(col.to_pylist(), dtype="string")  # type: ignore[attr-defined]
    return pd.to_numeric(text, errors="coerce").to_numpy(dtype=np.float64, na_value=np.nan)


def _parquet_batches(path: Path, lay: Layout, window: tuple[np.datetime64, np.datetime64] | None,
                     scan: _Scan, batch_rows: int) -> Iterator[tuple[np.ndarray, dict[str, object]]]:
    """Batches of the needed columns of the row groups the window may hit, with their file rows.

    Row groups whose statistics put every request time outside the window are not read but for their
    null counts (and their time columns, where those say a time is missing): a month of fhvhv is read a
    row group at a time, and only the window's row groups past their statistics.
    """
    import pyarrow as pa
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
        md = pf.metadata
        start = np.concatenate([[0], np.cumsum([md.row_group(g).num_rows for g in range(md.num_row_groups)])])
        scan.rows = int(start[-1])
        hit = set(range(md.num_row_groups))
        typ = pf.schema_arrow.field(lay.request).type
        if window is not None and pa.types.is_timestamp(typ) and typ.tz is None and md.num_row_groups:
            lo = pa.scalar(int(window[0].astype(np.int64)), pa.timestamp("s")).cast(typ)
            hi = pa.scalar(int((window[1] + np.timedelta64(1, "s")).astype(np.int64)), pa.timestamp("s")).cast(typ)
            frag = next(iter(ds.dataset(path, format="parquet").get_fragments()))
            expr = (ds.field(lay.request) >= lo) & (ds.field(lay.request) < hi)
            hit = {f.row_groups[0].id for f in frag.split_by_row_group(filter=expr)}
        times = list(dict.fromkeys([lay.request, lay.pickup, lay.dropoff]))
        index = {pf.schema_arrow.names[i]: i for i in range(len(pf.schema_arrow.names))}
        for g in range(md.num_row_groups):
            rg = md.row_group(g)
            if g not in hit:
                stats = [rg.column(index[c]).statistics for c in times]
                if all(st is not None and st.has_null_count and st.null_count == 0 for st in stats):
                    scan.outside += rg.num_rows
                    # min/max of the request column give the file's time range without a read.
                    st = rg.column(index[lay.request]).statistics
                    if st is not None and st.has_min_max:
                        scan.seen(np.array([np.datetime64(pd.Timestamp(st.min), "s"),
                                            np.datetime64(pd.Timestamp(st.max), "s")]))
                    continue
                tab = pf.read_row_group(g, columns=times)
                t = [_times(tab.column(c), str(path), c) for c in times]
                miss = np.logical_or.reduce([np.isnat(x) for x in t])
                scan.seen(t[0])
                scan.time_missing += int(miss.sum())
                scan.outside += int((~miss).sum())
                continue
            done = 0
            for batch in pf.iter_batches(batch_size=batch_rows, row_groups=[g], columns=lay.columns):
                rows = start[g] + done + np.arange(batch.num_rows, dtype=np.int64)
                done += batch.num_rows
                yield rows, {c: batch.column(c) for c in lay.columns}
    except InputError:
        raise
    except Exception as exc:  # ArrowInvalid, OSError, ...
        raise InputError(f"trips file {str(path)!r}: not a readable Parquet file ({_short(exc)})") from None


def _csv_batches(path: Path, lay: Layout, sep: str, scan: _Scan,
                 block_bytes: int) -> Iterator[tuple[np.ndarray, dict[str, object]]]:
    """Batches of the needed columns of a CSV (every column as text, parsed as today's reader does).

    A row with another number of fields than the header is skipped and counted (its file row is known:
    the reader runs on one thread).
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    skipped: list[int] = []

    def bad_row(row: object) -> str:
        number = getattr(row, "number", None)
        if number is None:
            return "error"
        skipped.append(int(number) - 2)  # line 1 is the header
        return "skip"

    try:
        reader = pacsv.open_csv(
            path,
            read_options=pacsv.ReadOptions(use_threads=False, block_size=block_bytes),
            parse_options=pacsv.ParseOptions(delimiter=sep, invalid_row_handler=bad_row),
            convert_options=pacsv.ConvertOptions(include_columns=lay.columns,
                                                 column_types={c: pa.string() for c in lay.columns}),
        )
        position = 0
        for batch in reader:
            k = batch.num_rows
            pos = position + np.arange(k, dtype=np.int64)
            position += k
            if skipped:  # the file rows of positions among the rows read, past the skipped ones
                s = np.sort(np.asarray(skipped, dtype=np.int64))
                rows = pos + np.searchsorted(s - np.arange(len(s)), pos, side="right")
            else:
                rows = pos
            yield rows, {c: batch.column(c) for c in lay.columns}
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"trips file {str(path)!r}: not a readable CSV ({_short(exc)})") from None
    scan.bad_fields = len(skipped)
    scan.rows = position + len(skipped)


def match_trips(
    network: RoadNetwork,
    path: str | Path,
    *,
    tolerance_m: float = TOLERANCE_M,
    time_window: tuple[str, str] | None = None,
    matcher: EdgeMatcher | None = None,
    kind: str | None = None,
    zones: str | Path | ZoneMap | None = None,
    zone_rule: str = "random-edge",
    zone_seed: int = 0,
    batch_rows: int = 262_144,
) -> TlcTrips:
    """Read a TLC trip file (Parquet or CSV, any kind), clean it and place both ends of every trip on ``network``.

    The file is read in batches of only the columns its kind needs (:mod:`rsopt.instances.tlc_kinds`), and
    every row is either dropped, counted for the first reason that applies, or kept; only kept trips
    are held, so a month of fhvhv need not fit in memory. In Parquet, row groups whose statistics put
    them outside ``time_window`` are not read.

    Parameters
    ----------
    tolerance_m
        Largest distance from a projected coordinate to its matched edge position.
    time_window
        ``(first, last)`` request timestamps (inclusive, ``YYYY-MM-DD HH:MM:SS``) of the rows to use:
        the pickup time, except for fhvhv, whose ``request_datetime`` is the request.
    matcher
        A matcher built for ``network`` before, to share it between files.
    kind
        ``"yellow"``, ``"green"``, ``"fhv"`` or ``"fhvhv"``; ``None`` tells it from the columns. A file of
        another kind than said is refused.
    zones
        A zone file (the TLC's taxi-zone shapefile or a GeoJSON with ``LocationID``, any CRS), or a
        :class:`~rsopt.instances.zones.ZoneMap` read before; needed by files with zones instead of
        coordinates (yellow and green since July 2016, fhv, fhvhv). Files with coordinates are matched
        by their coordinates and do not use it.
    zone_rule, zone_seed
        How a trip's zone becomes a network point (``"random-edge"``, the default, or ``"centroid"``) and
        the seed of ``random-edge`` (:mod:`rsopt.instances.zones`).
    batch_rows
        Rows per Parquet batch (CSV batches are 1 MB of text).

    Raises
    ------
    InputError
        The file cannot be read, lacks a column, is of another kind than said, has zones and no zone
        file is given, has no row in the time window, or no trip can be placed; the zone file is bad.
    """
    if not (math.isfinite(tolerance_m) and tolerance_m > 0):
        raise InputError(f"matching tolerance {tolerance_m!r} is not a positive number of meters")
    path = Path(path)
    trouble = file_trouble(path)
    if trouble:
        raise InputError(f"trips file {str(path)!r}: {trouble}")
    lay, sep = _header(path, kind)
    window = _window(time_window)
    if network.geo is None:
        project(network, np.zeros(0), np.zeros(0))  # raises: no geo-reference
    if matcher is None or matcher.network is not network:
        matcher = EdgeMatcher(network)
    zmap: ZoneMap | None = None
    if lay.zones is not None:
        if zones is None:
            raise InputError(f"trips file {str(path)!r}: kind {lay.kind} gives zones ({', '.join(lay.zones)}), "
                             "not coordinates: pass a zone file (--zones, the TLC's taxi-zone shapefile or GeoJSON)")
        zmap = zones if isinstance(zones, ZoneMap) else read_zones(zones, network, rule=zone_rule, seed=zone_seed,
                                                                   matcher=matcher)

    scan = _Scan()
    batches = (_parquet_batches(path, lay, window, scan, batch_rows) if sep is None
               else _csv_batches(path, lay, sep, scan, 1 << 20))
    fhvhv = lay.request != lay.pickup
    reasons = _reasons(lay)
    counts = dict.fromkeys(reasons, 0)
    kept: dict[str, list[np.ndarray]] = {}
    n_observed, obs_lo, obs_hi = 0, None, None
    points: dict[tuple[int, float], Point] = {}

    for rows, cols in batches:
        n = len(rows)
        req = _times(cols[lay.request], str(path), lay.request)
        pu = req if not fhvhv else _times(cols[lay.pickup], str(path), lay.pickup)
        do = _times(cols[lay.dropoff], str(path), lay.dropoff)
        scan.seen(req)
        alive = np.ones(n, dtype=bool)

        def drop(reason: str, bad: np.ndarray, alive: np.ndarray = alive) -> None:
            bad = np.asarray(bad, dtype=bool) & alive
            counts[reason] += int(bad.sum())
            alive[bad] = False

        drop(DROP_REASONS[0], np.isnat(req) | np.isnat(pu) | np.isnat(do))
        if window is not None:
            with np.errstate(invalid="ignore"):
                drop(DROP_REASONS[1], ~((req >= window[0]) & (req <= window[1])))
        observed = req[alive]
        if len(observed):
            n_observed += len(observed)
            obs_lo = observed.min() if obs_lo is None else min(obs_lo, observed.min())
            obs_hi = observed.max() if obs_hi is None else max(obs_hi, observed.max())
        if lay.coords is not None:
            part = _place_coords(network, matcher, tolerance_m, cols, lay, pu, do, alive, drop, points)
        else:
            assert zmap is not None
            part = _place_zones(network, zmap, cols, lay, req, pu, do, alive, drop, rows, points, fhvhv)
        if part is None:
            continue
        keep = np.flatnonzero(alive)
        part["row"] = rows[keep]
        part["request"], part["pickup"], part["dropoff"] = req[keep], pu[keep], do[keep]
        for name in lay.extras:
            col = cols[lay.extras[name]]
            if name == "on_scene_datetime":
                part[name] = _times(col, str(path), lay.extras[name])[keep]
            else:
                part[name] = np.asarray(col.take(keep).to_pylist(), dtype=object)  # type: ignore[attr-defined]
        for k, v in part.items():
            kept.setdefault(k, []).append(v)

    counts[DROP_REASONS[0]] += scan.time_missing
    if window is not None:
        counts[DROP_REASONS[1]] += scan.outside
    dropped: tuple[tuple[str, int], ...] = ((BAD_FIELDS, scan.bad_fields),) if scan.bad_fields else ()
    dropped += tuple(counts.items()) if window is not None else tuple(
        (r, c) for r, c in counts.items() if r != DROP_REASONS[1])
    n = scan.rows
    if n == 0:
        raise InputError(f"trips file {str(path)!r}: no data rows (only a header)")
    if window is not None and n_observed == 0 and scan.first is not None:
        raise InputError(
            f"trips file {str(path)!r}: no trip in the time window {time_window[0]} to {time_window[1]} "  # type: ignore[index]
            f"(its request times run from {scan.first} to {scan.last})".replace("T", " ")
        )
    cat = {k: np.concatenate(v) for k, v in kept.items()}
    m = len(cat.get("row", ()))
    if m:
        order = np.lexsort((cat["row"], cat["request"]))
        cat = {k: v[order] for k, v in cat.items()}
    seen = n_observed and obs_hi is not None and obs_lo is not None
    span = float((obs_hi - obs_lo) / np.timedelta64(1, "s")) if seen else 0.0  # type: ignore[operator]
    report = MatchReport(
        source=path.name, rows=n, kept=m, dropped=dropped, tolerance_m=float(tolerance_m),
        time_window=tuple(time_window) if time_window else None,  # type: ignore[arg-type]
        observed_rows=n_observed, observed_span_s=span, kind=lay.kind, where=lay.where,
        zones=zmap.as_dict() if zmap is not None else None,
    )
    if m == 0:
        worst = max(dropped, key=lambda c: c[1])
        raise InputError(
            f"trips file {str(path)!r}: no trip could be matched to network {network.name!r} "
            f"({n} rows; most dropped: {worst[0]}, {worst[1]}{_HINTS.get(worst[0], '')})"
        )
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    wait = ride = on_scene = None
    if fhvhv:
        wait = (cat["pickup"] - cat["request"]) / np.timedelta64(1, "s")
        if "on_scene_datetime" in cat:
            with np.errstate(invalid="ignore"):
                on_scene = (cat["on_scene_datetime"] - cat["request"]) / np.timedelta64(1, "s")
    if lay.kind == "fhvhv":
        ride = (cat["dropoff"] - cat["pickup"]) / np.timedelta64(1, "s")
    return TlcTrips(
        pickup_time=cat["request"], dropoff_time=cat["dropoff"],
        origin=tuple(cat["origin"]), destination=tuple(cat["destination"]),
        origin_edge=cat.get("eo", empty_i), origin_offset=cat.get("so", empty_f),
        destination_edge=cat.get("er", empty_i), destination_offset=cat.get("sr", empty_f),
        origin_gap_m=cat["go"], destination_gap_m=cat["gr"], origin_xy=cat["xy_o"], destination_xy=cat["xy_r"],
        row=cat["row"].astype(np.int64), report=report, kind=lay.kind,
        origin_zone=cat.get("zo"), destination_zone=cat.get("zr"),
        observed_pickup_time=cat["pickup"] if fhvhv else None,
        observed_wait_s=wait, observed_ride_s=ride, observed_on_scene_wait_s=on_scene,
        license=cat.get("hvfhs_license_num"), shared_request=_flag(cat.get("shared_request_flag")),
        shared_match=_flag(cat.get("shared_match_flag")),
    )


def _objects(items: list[Point]) -> np.ndarray:
    """A 1-d object array of points (``np.array`` would split the named tuples into columns)."""
    out = np.empty(len(items), dtype=object)
    for i, p in enumerate(items):
        out[i] = p
    return out


def _flag(v: np.ndarray | None) -> np.ndarray | None:
    return None if v is None else np.array([str(x).upper() == "Y" for x in v], dtype=bool)


def _reasons(lay: Layout) -> tuple[str, ...]:
    if lay.coords is not None:
        return DROP_REASONS
    if lay.request != lay.pickup:
        return ZONE_DROP_REASONS
    return tuple(r for r in ZONE_DROP_REASONS if r != PICKUP_BEFORE_REQUEST)


def _point(network: RoadNetwork, points: dict[tuple[int, float], Point], e: int, off: float) -> Point:
    key = (e, off)
    if key not in points:
        points[key] = network.edge_point(e, off)
    return points[key]


def _place_coords(network: RoadNetwork, matcher: EdgeMatcher, tolerance_m: float, cols: dict[str, object],
                  lay: Layout, pu: np.ndarray, do: np.ndarray, alive: np.ndarray, drop: Callable[..., None],
                  points: dict[tuple[int, float], Point]) -> dict[str, np.ndarray] | None:
    """Today's coordinate matching, on one batch (every step is row by row)."""
    assert lay.coords is not None
    n = len(alive)
    coords = np.column_stack([_numbers(cols[c]) for c in lay.coords])
    drop(DROP_REASONS[2], ~np.isfinite(coords).all(axis=1))
    drop(DROP_REASONS[3], (coords == 0).any(axis=1))
    with np.errstate(invalid="ignore"):
        drop(DROP_REASONS[4], ~(do > pu))
    xy_o = np.full((n, 2), np.nan)
    xy_r = np.full((n, 2), np.nan)
    idx = np.flatnonzero(alive)
    if len(idx):
        xy_o[idx] = project(network, coords[idx, 0], coords[idx, 1])
        xy_r[idx] = project(network, coords[idx, 2], coords[idx, 3])
    inside = np.zeros(n, dtype=bool)
    if len(idx):
        inside[idx] = matcher.inside(xy_o[idx], tolerance_m) & matcher.inside(xy_r[idx], tolerance_m)
    drop(DROP_REASONS[5], ~inside)
    idx = np.flatnonzero(alive)
    eo, so, go = (np.full(n, -1, dtype=np.int64), np.full(n, np.nan), np.full(n, np.inf))
    er, sr, gr = (np.full(n, -1, dtype=np.int64), np.full(n, np.nan), np.full(n, np.inf))
    eo[idx], so[idx], go[idx] = matcher.match(xy_o[idx], tolerance_m)
    drop(DROP_REASONS[6], eo < 0)
    idx = np.flatnonzero(alive)
    er[idx], sr[idx], gr[idx] = matcher.match(xy_r[idx], tolerance_m)
    drop(DROP_REASONS[7], er < 0)
    idx = np.flatnonzero(alive)
    origin = {int(i): network.edge_point(int(eo[i]), float(so[i])) for i in idx}
    dest = {int(i): network.edge_point(int(er[i]), float(sr[i])) for i in idx}
    same = np.zeros(n, dtype=bool)
    same[idx] = [origin[int(i)] == dest[int(i)] for i in idx]
    drop(DROP_REASONS[8], same)
    keep = np.flatnonzero(alive)
    return {
        "origin": _objects([origin[int(i)] for i in keep]),
        "destination": _objects([dest[int(i)] for i in keep]),
        "eo": eo[keep], "so": so[keep], "er": er[keep], "sr": sr[keep], "go": go[keep], "gr": gr[keep],
        "xy_o": xy_o[keep], "xy_r": xy_r[keep],
    }


def _place_zones(network: RoadNetwork, zmap: ZoneMap, cols: dict[str, object], lay: Layout, req: np.ndarray,
                 pu: np.ndarray, do: np.ndarray, alive: np.ndarray, drop: Callable[..., None], rows: np.ndarray,
                 points: dict[tuple[int, float], Point], fhvhv: bool) -> dict[str, np.ndarray] | None:
    """Zone placement on one batch: every reason is row by row, and the draws depend on the file row only."""
    assert lay.zones is not None
    n = len(alive)
    zf = np.column_stack([_numbers(cols[c]) for c in lay.zones])
    drop(ZONE_DROP_REASONS[2], ~(np.isfinite(zf) & (zf == np.round(zf))).all(axis=1))
    z = np.where(np.isfinite(zf), zf, -1).astype(np.int64)
    so, sr = zmap.state(z[:, 0]), zmap.state(z[:, 1])
    drop(ZONE_DROP_REASONS[3], (so == 1) | (sr == 1))
    with np.errstate(invalid="ignore"):
        drop(ZONE_DROP_REASONS[4], ~(do > pu))
        if fhvhv:
            drop(PICKUP_BEFORE_REQUEST, pu < req)
    drop(ZONE_DROP_REASONS[6], (so == 2) | (sr == 2))
    drop(ZONE_DROP_REASONS[7], (so == 3) | (sr == 3))
    drop(ZONE_DROP_REASONS[8], so == 4)
    drop(ZONE_DROP_REASONS[9], sr == 4)
    idx = np.flatnonzero(alive)
    if not len(idx):
        return None
    eo, oo = zmap.place(network, z[idx, 0], rows[idx], 0)
    er, orr = zmap.place(network, z[idx, 1], rows[idx], 1)
    if zmap.rule == "random-edge":  # an intra-zone trip that drew the origin's edge draws again, up to 8 times
        for attempt in range(1, 9):
            again = np.flatnonzero(eo == er)
            if not len(again):
                break
            er[again], orr[again] = zmap.place(network, z[idx[again], 1], rows[idx[again]], 1, attempt)
    both_e, both_s = np.concatenate([eo, er]), np.concatenate([oo, orr])
    pairs, inv = np.unique(np.column_stack([both_e.astype(np.float64), both_s]), axis=0, return_inverse=True)
    inv = np.asarray(inv).reshape(-1)
    pts = [_point(network, points, int(e), float(s)) for e, s in pairs]
    ident: dict[Point, int] = {}
    pid = np.array([ident.setdefault(p, len(ident)) for p in pts], dtype=np.int64)
    pxy = np.array([shape_xy(network, int(e), float(s)) for e, s in pairs]).reshape(-1, 2)
    io, ir = inv[: len(idx)], inv[len(idx):]
    same = np.zeros(n, dtype=bool)
    same[idx] = pid[io] == pid[ir]
    drop(ZONE_DROP_REASONS[10], same)
    sel = ~same[idx]
    keep = idx[sel]
    return {
        "origin": _objects([pts[k] for k in io[sel]]),
        "destination": _objects([pts[k] for k in ir[sel]]),
        "eo": eo[sel], "so": oo[sel], "er": er[sel], "sr": orr[sel],
        "go": np.full(len(keep), np.nan), "gr": np.full(len(keep), np.nan),
        "xy_o": pxy[io[sel]], "xy_r": pxy[ir[sel]],
        "zo": z[keep, 0], "zr": z[keep, 1],
    }
