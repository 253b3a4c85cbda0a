"""TLC taxi zones mapped to points of a road network.

A zone file is the TLC's taxi-zone shapefile (``taxi_zones.shp`` with its ``.prj``, EPSG:2263) or a
GeoJSON, any CRS, with a ``LocationID`` and a polygon per zone; it is read with geopandas (pyogrio)
and projected to the network's planar meters (its own projection plus its net offset, as
:func:`rsopt.instances.tlc.project` places longitude/latitude). Rows with the same ``LocationID`` are one zone
(the TLC's file has zones 56 and 103 in several rows).

Every zone of the file is accounted for (:data:`ZONE_COUNTS`): dropped as unknown (264 and 265, the
TLC's "Unknown" and "Outside of NYC"), outside the network's area (no part of it in the convex hull
of the edges), without a road of the network (in the area, but no drivable edge's midpoint inside it),
or mapped. A trip's end in a mapped zone goes to a network point by a named rule
(:data:`ZONE_RULES`):

``random-edge`` (default)
    The midpoint of an edge drawn among the edges whose midpoint lies inside the zone, with
    probability proportional to edge length (the uniform-by-length rule of the Poisson demand). The
    draw is seeded by ``(seed, file row, end)`` alone, so a trip keeps its point whatever the time
    window or the other rows.
``centroid``
    The network point nearest to the zone's centroid (planar, in the network's frame); every trip of
    the zone starts or ends there. For a concave zone it may lie outside the zone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rsopt.core.errors import InputError, file_trouble
from rsopt.core.network import RoadNetwork
from rsopt.instances.matching import EdgeMatcher, shape_xy

ZONE_RULES = ("random-edge", "centroid")
#: The TLC's unknown zones: 264 "Unknown" (NV) and 265 "Outside of NYC" (NA), in no zone file's polygons.
UNKNOWN_ZONES = (264, 265)
ZONE_COUNTS = ("zones in the file", "unknown (264, 265)", "outside the network area",
               "without a road of the network", "mapped")
ID_COLUMN = "LocationID"


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0][:160] if text else "") or type(exc).__name__


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finalizer: a well-mixed uint64 of each uint64."""
    with np.errstate(over="ignore"):
        x = (x + np.uint64(0x9E3779B97F4A7C15)).astype(np.uint64)
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return x ^ (x >> np.uint64(31))


def uniform(seed: int, row: np.ndarray, end: int, attempt: int = 0) -> np.ndarray:
    """A uniform number in [0, 1) for each file row, a pure function of (seed, row, end, attempt)."""
    with np.errstate(over="ignore"):
        h = _mix(np.full(len(row), np.uint64(seed), dtype=np.uint64))
        h = _mix(h ^ np.asarray(row, dtype=np.uint64))
        h = _mix(h ^ np.uint64(end * 1_000_003 + attempt))
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


@dataclass(frozen=True, eq=False)
class ZoneMap:
    """The zones of a zone file mapped to a network, and how many of them were dropped for each reason.

    Attributes
    ----------
    status
        Per zone id of the file (and 264, 265): ``"mapped"``, or the reason it was dropped.
    edges, cum_length
        Per mapped zone: the edges whose midpoint lies inside it, and their cumulative lengths.
    centroid_point
        Per mapped zone (``centroid`` rule): the network point nearest its centroid.
    """

    source: str
    rule: str
    seed: int
    status: dict[int, str]
    edges: dict[int, np.ndarray]
    cum_length: dict[int, np.ndarray]
    centroid_point: dict[int, tuple[int, float]]
    counts: tuple[tuple[str, int], ...]

    def state(self, zone: np.ndarray) -> np.ndarray:
        """Per zone id: 0 mapped, 1 unknown, 2 not in the file, 3 outside the area, 4 without a road."""
        code = {"mapped": 0, ZONE_COUNTS[1]: 1, ZONE_COUNTS[2]: 3, ZONE_COUNTS[3]: 4}
        top = max(max(self.status), max(UNKNOWN_ZONES))
        if not hasattr(self, "_lookup"):
            table = np.full(top + 1, 2, dtype=np.int8)
            for z, s in self.status.items():
                if 0 <= z <= top:
                    table[z] = code[s]
            object.__setattr__(self, "_lookup", table)
        table = self._lookup  # type: ignore[attr-defined]
        zone = np.asarray(zone, dtype=np.int64)
        inside = (zone >= 0) & (zone <= top)
        out = np.full(len(zone), 2, dtype=np.int8)
        out[inside] = table[zone[inside]]
        out[np.isin(zone, UNKNOWN_ZONES)] = 1
        return out

    def place(self, network: RoadNetwork, zone: np.ndarray, row: np.ndarray, end: int,
              attempt: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Edge and offset of each trip end in a mapped ``zone`` (``end``: 0 origin, 1 destination)."""
        n = len(zone)
        edge = np.full(n, -1, dtype=np.int64)
        offset = np.full(n, np.nan)
        if self.rule == "centroid":
            for z in np.unique(zone):
                e, off = self.centroid_point[int(z)]
                edge[zone == z], offset[zone == z] = e, off
            return edge, offset
        u = uniform(self.seed, row, end, attempt)
        for z in np.unique(zone):
            at = np.flatnonzero(zone == z)
            cum = self.cum_length[int(z)]
            k = np.minimum(np.searchsorted(cum, u[at] * cum[-1], side="right"), len(cum) - 1)
            edge[at] = self.edges[int(z)][k]
        offset = network.edge_length[edge] / 2.0
        return edge, offset

    def as_dict(self) -> dict[str, object]:
        return {"source": self.source, "rule": self.rule, "seed": self.seed, "counts": dict(self.counts)}


def read_zones(path: str | Path, network: RoadNetwork, *, rule: str = "random-edge", seed: int = 0,
               matcher: EdgeMatcher | None = None) -> ZoneMap:
    """Read a zone file and map its zones to ``network`` by ``rule`` (see the module's docstring).

    Raises
    ------
    InputError
        The file is missing or unreadable, has no CRS, no ``LocationID`` column, a non-integer id or a
        geometry that is no polygon; the rule is unknown; the network has no geo-reference; no zone
        has a road of the network.
    """

    path = Path(path)
    if rule not in ZONE_RULES:
        raise InputError(f"zone rule {rule!r}: not one of {', '.join(ZONE_RULES)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"zone seed {seed!r} is not an integer >= 0")
    trouble = file_trouble(path)
    if trouble:
        raise InputError(f"zone file {str(path)!r}: {trouble}")
    if network.geo is None:
        raise InputError(f"network {network.name!r}: no geo-reference, cannot place the zones of {path.name}")
    import geopandas as gpd  # deferred: only zone files need it
    import shapely

    try:
        gdf = gpd.read_file(path, engine="pyogrio")
    except Exception as exc:  # pyogrio raises DataSourceError, DataLayerError, ...
        raise InputError(f"zone file {str(path)!r}: not a readable shapefile or GeoJSON ({_short(exc)})") from None
    cols = {str(c).lower(): c for c in gdf.columns}
    if ID_COLUMN.lower() not in cols:
        raise InputError(f"zone file {str(path)!r}: no {ID_COLUMN} column (columns: "
                         f"{', '.join(str(c) for c in gdf.columns if c != gdf.geometry.name)})")
    if gdf.crs is None:
        raise InputError(f"zone file {str(path)!r}: no coordinate reference system (a shapefile needs its .prj)")
    ids = np.asarray(gdf[cols[ID_COLUMN.lower()]], dtype=object)
    try:
        idf = np.array([float(v) for v in ids], dtype=np.float64)
    except (TypeError, ValueError):
        idf = np.full(len(ids), np.nan)
    if not np.all(np.isfinite(idf) & (idf == np.round(idf))):
        raise InputError(f"zone file {str(path)!r}: a {ID_COLUMN} is not an integer")
    geoms = gdf.geometry
    bad = ~(geoms.notna() & geoms.geom_type.isin(["Polygon", "MultiPolygon"]))
    if bool(bad.any()):
        raise InputError(f"zone file {str(path)!r}: {int(bad.sum())} zone(s) without a polygon "
                         f"(first: {ID_COLUMN} {int(idf[np.flatnonzero(bad.to_numpy())[0]])})")
    try:
        planar = geoms.to_crs(network.geo.proj_params).translate(*network.geo.net_offset)
    except Exception as exc:
        raise InputError(f"zone file {str(path)!r}: cannot project to network {network.name!r} "
                         f"({_short(exc)})") from None
    zone_ids = idf.astype(np.int64)
    polys: dict[int, object] = {}
    for z in np.unique(zone_ids):
        parts = planar.to_numpy()[zone_ids == z]
        polys[int(z)] = parts[0] if len(parts) == 1 else shapely.union_all(parts)

    em = matcher if matcher is not None and matcher.network is network else EdgeMatcher(network)
    hull = shapely.convex_hull(shapely.MultiPoint(np.concatenate(em.polylines)))
    mid = np.array([shape_xy(network, e, float(network.edge_length[e]) / 2.0) for e in range(network.n_edges)])
    mid_pts = shapely.points(mid)
    order = list(polys)
    tree = shapely.STRtree([polys[z] for z in order])
    pt_idx, poly_idx = tree.query(mid_pts, predicate="within")

    status: dict[int, str] = {}
    edges: dict[int, np.ndarray] = {}
    cum: dict[int, np.ndarray] = {}
    centroid: dict[int, tuple[int, float]] = {}
    for k, z in enumerate(order):
        if z in UNKNOWN_ZONES:
            status[z] = ZONE_COUNTS[1]
            continue
        inside = np.sort(pt_idx[poly_idx == k])
        if len(inside):
            status[z] = "mapped"
            edges[z] = inside.astype(np.int64)
            cum[z] = np.cumsum(network.edge_length[inside].astype(np.float64))
        elif shapely.intersects(polys[z], hull):
            status[z] = ZONE_COUNTS[3]
        else:
            status[z] = ZONE_COUNTS[2]
    for z in UNKNOWN_ZONES:
        status.setdefault(z, ZONE_COUNTS[1])
    mapped = [z for z in order if status[z] == "mapped"]
    if rule == "centroid":
        for z in mapped:
            c = np.array(shapely.get_coordinates(shapely.centroid(polys[z]))[0])
            d, _ = em.tree.query(c)
            e, off, _ = em.match(c[None, :], float(d) + em.step + 1e-6)
            centroid[z] = (int(e[0]), float(off[0]))
    in_file = [z for z in order]
    counts = (
        (ZONE_COUNTS[0], len(in_file)),
        (ZONE_COUNTS[1], sum(1 for z in in_file if status[z] == ZONE_COUNTS[1])),
        (ZONE_COUNTS[2], sum(1 for z in in_file if status[z] == ZONE_COUNTS[2])),
        (ZONE_COUNTS[3], sum(1 for z in in_file if status[z] == ZONE_COUNTS[3])),
        (ZONE_COUNTS[4], len(mapped)),
    )
    if not mapped:
        raise InputError(f"zone file {str(path)!r}: no zone holds a road of network {network.name!r} "
                         f"({len(in_file)} zones: {counts[2][1]} outside its area, {counts[3][1]} without a road)")
    return ZoneMap(source=path.name, rule=rule, seed=int(seed), status=status, edges=edges, cum_length=cum,
                   centroid_point=centroid, counts=counts)
