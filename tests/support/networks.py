"""Small road networks and random points on them."""

from __future__ import annotations

import numpy as np

from rsopt.core.network import Point, RoadNetwork, build_network, node_point


def line_graph(n: int, length: float = 1.0, two_way: bool = True, speed: float = 13.9) -> RoadNetwork:
    """Junctions 0..n-1 on a line, ``length`` meters apart (two-way unless told)."""
    edges = []
    for a in range(n - 1):
        edges.append((f"{a}to{a + 1}", a, a + 1, length, speed))
        if two_way:
            edges.append((f"{a + 1}to{a}", a + 1, a, length, speed))
    xy = np.array([(a * length, 0.0) for a in range(n)])
    return build_network(f"line{n}", [str(a) for a in range(n)], xy, edges)


def random_point(net: RoadNetwork, rng: np.random.Generator) -> Point:
    if rng.random() < 0.3:
        return node_point(int(rng.integers(net.n_nodes)))
    e = int(rng.integers(net.n_edges))
    return net.edge_point(e, float(rng.uniform(0.05, 0.95)) * float(net.edge_length[e]))


def quarter_point(net: RoadNetwork, rng: np.random.Generator) -> Point:
    """A junction, or a point a quarter, half or three quarters along an edge: exact ties are common."""
    if rng.random() < 0.4:
        return node_point(int(rng.integers(net.n_nodes)))
    e = int(rng.integers(net.n_edges))
    return net.edge_point(e, float(rng.choice([0.25, 0.5, 0.75])) * float(net.edge_length[e]))
