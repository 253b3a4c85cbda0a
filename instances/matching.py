"""Matching points to a road network: the edges' shapes, a KD-tree of points along them, and the nearest
edge position to a planar point (the TLC trips' ends, the taxi zones' centroids and edges).

:mod:`rsopt.instances.tlc` matches trip ends with it and :mod:`rsopt.instances.zones` places zones; both import it,
so that neither imports the other.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from rsopt.core.network import RoadNetwork

#: Spacing (m) of the sample points indexed along edge shapes; a candidate segment is never missed
#: because its nearest point lies within half a step of a sample.
_SAMPLE_STEP = 5.0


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


__all__ = ["EdgeMatcher", "edge_polylines", "shape_xy"]
