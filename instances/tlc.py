"""NYC TLC yellow-taxi trip records: read, clean, project, match to a road network, and report.

Every row of a file is accounted for: it is either kept (both ends matched to the network) or dropped
for the first of these reasons that applies, in this order (:data:`DROP_REASONS`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial import ConvexHull, QhullError, cKDTree

from rsopt.core.errors import InputError, file_trouble
from rsopt.core.network import Point, RoadNetwork

PICKUP_TIME = "tpep_pickup_datetime"
DROPOFF_TIME = "tpep_dropoff_datetime"
COORDS = ("pickup_longitude", "pickup_latitude", "dropoff_longitude", "dropoff_latitude")
COLUMNS = (PICKUP_TIME, DROPOFF_TIME, *COORDS)
TIME_FORMAT = "%Y-%m-%d %H:%M:%S"

#: Default matching tolerance (m): a street is 18-30 m wide in Manhattan and GPS fixes between tall
#: buildings are off by tens of meters; farther than this, the trip's street is most likely not in
#: the network (a footway, a street cut off at the border).
TOLERANCE_M = 30.0

#: Spacing (m) of the sample points indexed along edge shapes; a candidate segment is never missed
#: because its nearest point lies within half a step of a sample.
_SAMPLE_STEP = 5.0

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
        Distance from the projected coordinate to the matched edge position.
    origin_xy, destination_xy
        Projected coordinates (the network's planar meters).
    row
        Row of each trip in the file (0-based, header excluded): the external id.
    report
        What was kept and dropped.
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
def edge_polylines(network: RoadNetwork) -> list[np.ndarray]:
    """Every edge's polyline in planar meters: its shape, or the chord between its junctions."""
    return [_edge_polyline(network, e) for e in range(network.n_edges)]


def _edge_polyline(network: RoadNetwork, edge: int) -> np.ndarray:
    shape = None if network.edge_shapes is None else network.edge_shapes[edge]
    if shape is None or len(shape) < 2 or _polyline_length(shape) <= 0:
        shape = network.node_xy[[network.edge_from[edge], network.edge_to[edge]]]
    return np.asarray(shape, dtype=np.float64)


def _polyline_length(p: np.ndarray) -> float:
    return float(np.hypot(*np.diff(np.asarray(p, dtype=float), axis=0).T).sum())


def shape_xy(network: RoadNetwork, edge: int, offset: float) -> np.ndarray:
    """The planar position ``offset`` meters along ``edge``, on its shape (scaled to the edge length)."""
    line = _edge_polyline(network, edge)
    seg = np.hypot(*np.diff(line, axis=0).T)
    s = offset / float(network.edge_length[edge]) * seg.sum()
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
    frac = 0.0 if seg[k] <= 0 else (s - cum[k]) / seg[k]
    return line[k] + (line[k + 1] - line[k]) * min(max(frac, 0.0), 1.0)


class EdgeMatcher:
    """Nearest edge position to planar points, through a KD-tree over points sampled along edge shapes.

    Candidates are the segments with a sample within ``tolerance + step/2`` of the query; the exact
    projection on each candidate decides. Ties go to the lowest edge index, so matching is deterministic.
    """

    def __init__(self, network: RoadNetwork, step: float = _SAMPLE_STEP) -> None:
        self.network = network
        self.step = step
        self.polylines = edge_polylines(network)
        a_list, b_list, edge_list, start_list, scale_list = [], [], [], [], []
        for e, line in enumerate(self.polylines):
            seg = np.hypot(*np.diff(line, axis=0).T)
            total = seg.sum()
            cum = np.concatenate([[0.0], np.cumsum(seg)])[:-1]
            keep = seg > 0
            a_list.append(line[:-1][keep])
            b_list.append(line[1:][keep])
            edge_list.append(np.full(int(keep.sum()), e, dtype=np.int64))
            start_list.append(cum[keep])
            # Offsets are meters of the edge's length, which SUMO may set apart from its shape's length.
            scale_list.append(np.full(int(keep.sum()), float(network.edge_length[e]) / max(total, 1e-12)))
        self.seg_a = np.concatenate(a_list)
        self.seg_b = np.concatenate(b_list)
        self.seg_edge = np.concatenate(edge_list)
        self.seg_start = np.concatenate(start_list)
        self.seg_scale = np.concatenate(scale_list)
        d = self.seg_b - self.seg_a
        self.seg_len = np.hypot(d[:, 0], d[:, 1])
        counts = np.maximum(np.ceil(self.seg_len / step).astype(np.int64), 1) + 1
        seg_of_sample = np.repeat(np.arange(len(counts)), counts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        frac = (np.arange(counts.sum()) - np.repeat(first, counts)) / np.repeat(counts - 1, counts)
        samples = self.seg_a[seg_of_sample] + d[seg_of_sample] * frac[:, None]
        self.sample_seg = seg_of_sample
        self.tree = cKDTree(samples)
        all_xy = np.concatenate(self.polylines)
        self.hull = _hull_equations(all_xy)

    def inside(self, xy: np.ndarray, margin: float) -> np.ndarray:
        """Whether points lie in the convex hull of the edges, widened by ``margin`` meters."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if self.hull is None:
            return np.ones(len(xy), dtype=bool)
        normals, offsets = self.hull
        return np.asarray(np.all((xy @ normals.T + offsets) <= margin, axis=1), dtype=bool)

    def match(self, xy: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest edge position of every point within ``tolerance``.

        Returns
        -------
        edge, offset, gap
            Edge index (-1 where no edge is within the tolerance), offset along it in meters of the
            edge length, and the distance from the point to that position.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        n = len(xy)
        edge = np.full(n, -1, dtype=np.int64)
        offset = np.full(n, np.nan)
        gap = np.full(n, np.inf)
        if n == 0:
            return edge, offset, gap
        hits = self.tree.query_ball_point(xy, r=tolerance + self.step / 2 + 1e-9)
        lens = np.fromiter((len(h) for h in hits), dtype=np.int64, count=n)
        if lens.sum() == 0:
            return edge, offset, gap
        q = np.repeat(np.arange(n), lens)
        seg = self.sample_seg[np.concatenate([np.asarray(h, dtype=np.int64) for h in hits if len(h)])]
        # One row per (query, segment) candidate.
        pairs = np.unique(np.stack([q, seg], axis=1), axis=0)
        q, seg = pairs[:, 0], pairs[:, 1]
        a, b = self.seg_a[seg], self.seg_b[seg]
        d = b - a
        t = np.clip(np.einsum("ij,ij->i", xy[q] - a, d) / self.seg_len[seg] ** 2, 0.0, 1.0)
        proj = a + d * t[:, None]
        dist = np.hypot(*(xy[q] - proj).T)
        e = self.seg_edge[seg]
        off = (self.seg_start[seg] + t * self.seg_len[seg]) * self.seg_scale[seg]
        order = np.lexsort((e, dist, q))
        q, dist, e, off = q[order], dist[order], e[order], off[order]
        first = np.concatenate([[True], q[1:] != q[:-1]])
        q, dist, e, off = q[first], dist[first], e[first], off[first]
        ok = dist <= tolerance
        edge[q[ok]] = e[ok]
        offset[q[ok]] = np.minimum(off[ok], self.network.edge_length[e[ok]])
        gap[q[ok]] = dist[ok]
        return edge, offset, gap


def _hull_equations(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        hull = ConvexHull(xy)
    except (QhullError, ValueError):  # all points on a line: no area to test against
        return None
    eq = hull.equations  # unit outward normals and offsets: inside iff n.x + c <= 0
    return eq[:, :2], eq[:, 2]


# ---------------------------------------------------------------------------------------- reading
def read_tlc(path: str | Path) -> pd.DataFrame:
    """The columns of a TLC yellow-taxi CSV (``.csv`` or ``.csv.gz``) that matching needs, as read."""
    path = Path(path)
    trouble = file_trouble(path)
    if trouble:
        raise InputError(f"trips file {str(path)!r}: {trouble}")
    try:
        head = pd.read_csv(path, nrows=0)
        sep = _separator(head)
        if sep != ",":
            head = pd.read_csv(path, nrows=0, sep=sep)
    except Exception as exc:  # pandas raises many types (ParserError, UnicodeDecodeError, BadGzipFile, ...)
        raise InputError(f"trips file {str(path)!r}: not a readable CSV ({_short(exc)})") from None
    missing = [c for c in COLUMNS if c not in head.columns]
    if missing:
        raise InputError(f"trips file {str(path)!r}: missing column(s) {', '.join(missing)}")
    try:
        df = pd.read_csv(path, usecols=list(COLUMNS), dtype={c: "string" for c in COLUMNS}, sep=sep)
    except Exception as exc:
        raise InputError(f"trips file {str(path)!r}: not a readable CSV ({_short(exc)})") from None
    return df


def _separator(head: pd.DataFrame) -> str:
    """The field separator: ``,`` unless the header read with commas is one column split by ``;`` or a tab."""
    if len(head.columns) == 1:
        name = str(head.columns[0])
        for sep in (";", "\t", "|"):
            if any(c in name.split(sep) for c in COLUMNS):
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


def match_trips(
    network: RoadNetwork,
    path: str | Path,
    *,
    tolerance_m: float = TOLERANCE_M,
    time_window: tuple[str, str] | None = None,
    matcher: EdgeMatcher | None = None,
) -> TlcTrips:
    """Read a TLC file, clean it and match both ends of every trip to ``network``.

    Parameters
    ----------
    tolerance_m
        Largest distance from a projected coordinate to its matched edge position.
    time_window
        ``(first, last)`` pickup timestamps (inclusive, ``YYYY-MM-DD HH:MM:SS``) of the rows to use.
    matcher
        A matcher built for ``network`` before, to share it between files.

    Raises
    ------
    InputError
        The file cannot be read, lacks a column, or no trip can be matched.
    """
    if not (math.isfinite(tolerance_m) and tolerance_m > 0):
        raise InputError(f"matching tolerance {tolerance_m!r} is not a positive number of meters")
    path = Path(path)
    df = read_tlc(path)
    n = len(df)
    pickup = _parse_times(df[PICKUP_TIME])
    dropoff = _parse_times(df[DROPOFF_TIME])
    coords = np.column_stack([pd.to_numeric(df[c], errors="coerce").to_numpy(dtype=np.float64) for c in COORDS])

    alive = np.ones(n, dtype=bool)
    counts: list[tuple[str, int]] = []

    def drop(reason: str, bad: np.ndarray) -> None:
        bad = np.asarray(bad, dtype=bool) & alive
        counts.append((reason, int(bad.sum())))
        alive[bad] = False

    drop(DROP_REASONS[0], pickup.isna().to_numpy() | dropoff.isna().to_numpy())
    pu = pickup.to_numpy(dtype="datetime64[s]")
    do = dropoff.to_numpy(dtype="datetime64[s]")
    if time_window is not None:
        try:
            lo, hi = (np.datetime64(pd.Timestamp(s).to_datetime64(), "s") for s in time_window)
        except (TypeError, ValueError):
            raise InputError(f"time window {time_window!r}: not two timestamps YYYY-MM-DD HH:MM:SS") from None
        with np.errstate(invalid="ignore"):
            drop(DROP_REASONS[1], ~((pu >= lo) & (pu <= hi)))
    observed = pu[alive]
    span = float((observed.max() - observed.min()) / np.timedelta64(1, "s")) if len(observed) else 0.0
    n_observed = int(alive.sum())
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
    elif network.geo is None:
        project(network, coords[:0, 0], coords[:0, 1])  # raises: no geo-reference
    if matcher is None or matcher.network is not network:
        matcher = EdgeMatcher(network)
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
    keep = keep[np.lexsort((keep, pu[keep]))]
    report = MatchReport(
        source=path.name, rows=n, kept=len(keep), dropped=tuple(counts), tolerance_m=float(tolerance_m),
        time_window=tuple(time_window) if time_window else None,  # type: ignore[arg-type]
        observed_rows=n_observed, observed_span_s=span,
    )
    if n == 0:
        raise InputError(f"trips file {str(path)!r}: no data rows (only a header)")
    if len(keep) == 0:
        worst = max(counts, key=lambda c: c[1])
        raise InputError(
            f"trips file {str(path)!r}: no trip could be matched to network {network.name!r} "
            f"({n} rows; most dropped: {worst[0]}, {worst[1]}{_HINTS.get(worst[0], '')})"
        )
    return TlcTrips(
        pickup_time=pu[keep], dropoff_time=do[keep],
        origin=tuple(origin[int(i)] for i in keep), destination=tuple(dest[int(i)] for i in keep),
        origin_edge=eo[keep], origin_offset=so[keep], destination_edge=er[keep], destination_offset=sr[keep],
        origin_gap_m=go[keep], destination_gap_m=gr[keep], origin_xy=xy_o[keep], destination_xy=xy_r[keep],
        row=keep.astype(np.int64), report=report,
    )
