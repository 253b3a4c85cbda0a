"""Road networks: point distances, routes, travel times and the strongly connected restriction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rsopt.core.errors import InputError
from rsopt.core.network import Point, RoadNetwork, build_network, grid_network, manhattan_grid, node_point


def o8_network() -> RoadNetwork:
    """The O8 oracle's graph: 0->1 (3), 1->2 (2), 1->3 (4), 3->0 (1); node 2 is a dead end."""
    return RoadNetwork(
        name="o8",
        node_ids=("0", "1", "2", "3"),
        node_xy=np.array([[0.0, 0.0], [3.0, 0.0], [5.0, 0.0], [3.0, -4.0]]),
        edge_ids=("0to1", "1to2", "1to3", "3to0"),
        edge_from=np.array([0, 1, 1, 3]),
        edge_to=np.array([1, 2, 3, 0]),
        edge_length=np.array([3.0, 2.0, 4.0, 1.0]),
        edge_speed=np.full(4, np.inf),
    )


def test_o8_point_distances() -> None:
    """d(x, ·) on the O8 graph matches the hand-worked values, including the unreachable case."""
    net = o8_network()
    x = net.edge_point(0, 1.0)
    assert net.distance(x, net.edge_point(0, 2.5)) == pytest.approx(1.5)
    assert net.distance(net.edge_point(0, 2.5), x) == pytest.approx(6.5)  # 0.5 + 4 + 1 + 1, no U-turn
    assert math.isinf(net.distance(node_point(2), x))
    assert net.distance(x, node_point(2)) == pytest.approx(4.0)
    assert net.distance(x, net.edge_point(2, 2.0)) == pytest.approx(4.0)
    assert net.distance(x, net.edge_point(3, 0.5)) == pytest.approx(6.5)
    assert net.distance(x, x) == 0.0
    assert not net.is_strongly_connected()


def test_o8_routes_add_up() -> None:
    """Routes are edge segments that chain head to tail and sum to the distance."""
    net = o8_network()
    x = net.edge_point(0, 1.0)
    y = net.edge_point(3, 0.5)
    assert net.route(x, y) == [(0, 1.0, 3.0), (2, 0.0, 4.0), (3, 0.0, 0.5)]
    back = net.route(net.edge_point(0, 2.5), x)
    assert back == [(0, 2.5, 3.0), (2, 0.0, 4.0), (3, 0.0, 1.0), (0, 0.0, 1.0)]
    assert sum(b - a for _, a, b in back) == pytest.approx(6.5)
    assert net.route(x, x) == []
    assert net.route(x, net.edge_point(0, 2.0)) == [(0, 1.0, 2.0)]


def test_edge_point_snaps_to_junctions() -> None:
    """Offsets at an edge's ends are its junctions, so equal positions compare equal."""
    net = o8_network()
    assert net.edge_point(0, 0.0) == node_point(0)
    assert net.edge_point(0, 3.0) == node_point(1)
    assert net.edge_point(1, 1e-12) == node_point(1)
    assert net.edge_point(0, 1.0) == Point(-1, 0, 1.0)
    with pytest.raises(ValueError):
        net.edge_point(0, 3.5)


def small_manhattan() -> RoadNetwork:
    """3 avenues x 3 streets, 100 m x 10 m blocks: street 1 runs west only, avenue 1 south only."""
    return manhattan_grid(avenues=3, streets=3, block_x=100.0, block_y=10.0)


def nid(net: RoadNetwork, name: str) -> int:
    return net.node_ids.index(name)


def test_one_way_streets() -> None:
    """One-way streets force the way around a block; mid-edge points add their partial edges."""
    net = small_manhattan()
    a0, a1 = nid(net, "s1a0"), nid(net, "s1a1")
    # s1a0 -> s1a1 against street 1: up avenue 0 (10), along street 2 (100), down avenue 1 (10).
    assert net.dist[a0, a1] == pytest.approx(120.0)
    assert net.dist[a1, a0] == pytest.approx(100.0)
    e = net.edge_between(a1, a0)
    x = net.edge_point(e, 30.0)  # 30 m west of s1a1
    y = net.edge_point(e, 10.0)  # behind x on the same edge
    assert net.distance(x, node_point(a0)) == pytest.approx(70.0)
    assert net.distance(node_point(a0), x) == pytest.approx(150.0)
    assert net.distance(x, y) == pytest.approx(70.0 + 120.0 + 10.0)
    assert net.distance(y, x) == pytest.approx(20.0)
    segs = net.route(x, y)
    assert sum(b - a for _, a, b in segs) == pytest.approx(net.distance(x, y))
    for (e1, _, _), (e2, _, _) in zip(segs[:-1], segs[1:], strict=True):
        assert net.edge_to[e1] == net.edge_from[e2]
    # Travel time at a uniform speed is distance over speed (docs/formulation.md, Conventions).
    assert net.distance(x, y) / 10.0 == pytest.approx(20.0)


def test_distance_matrix_matches_pairwise() -> None:
    """The vectorized distance matrix equals the point-by-point distance."""
    net = small_manhattan()
    rng = np.random.default_rng(7)
    pts = [node_point(3)] + [
        net.edge_point(int(e), float(rng.uniform(0, net.edge_length[e]))) for e in rng.integers(0, net.n_edges, 12)
    ]
    mat = net.distance_matrix(pts, pts)
    for i, p in enumerate(pts):
        for j, q in enumerate(pts):
            assert mat[i, j] == pytest.approx(net.distance(p, q))


def test_fastest_times_use_edge_speed_limits() -> None:
    """Edge time is length / min(vehicle speed, limit): a longer fast detour can beat a slow direct edge."""
    net = RoadNetwork(
        name="detour",
        node_ids=("A", "B", "C"),
        node_xy=np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 30.0]]),
        edge_ids=("AB", "AC", "CB", "BA"),
        edge_from=np.array([0, 0, 2, 1]),
        edge_to=np.array([1, 2, 1, 0]),
        edge_length=np.array([100.0, 60.0, 60.0, 100.0]),
        edge_speed=np.array([5.0, 20.0, 20.0, 5.0]),
    )
    times, _ = net.fastest_times(10.0)
    assert times[0, 1] == pytest.approx(12.0)  # 60/10 + 60/10 beats 100/5
    assert net.dist[0, 1] == pytest.approx(100.0)  # the shortest path is still the direct edge
    slow, _ = net.fastest_times(4.0)
    assert slow[0, 1] == pytest.approx(25.0)  # 100/4 beats 60/4 + 60/4
    assert times[1, 0] == pytest.approx(20.0)


def test_grid_diameter_is_3000() -> None:
    """The 11x11 grid with 150 m blocks has diameter 3000 m (= D, the paper's §V-A)."""
    net = grid_network(11, 11, 150.0)
    assert net.n_nodes == 121 and net.n_edges == 440
    assert net.diameter == pytest.approx(3000.0)
    assert net.is_strongly_connected()


def test_scc_drops_dead_end_appendix() -> None:
    """A dead-end appendix and a source-only junction are dropped and reported."""
    ids = ["a", "b", "c", "dead", "src"]
    xy = np.array([[0, 0], [100, 0], [50, 80], [200, 0], [-100, 0]], dtype=float)
    edges = [
        ("ab", 0, 1, 100.0, 10.0), ("ba", 1, 0, 100.0, 10.0),
        ("bc", 1, 2, 94.0, 10.0), ("cb", 2, 1, 94.0, 10.0),
        ("ca", 2, 0, 94.0, 10.0), ("ac", 0, 2, 94.0, 10.0),
        ("b-dead", 1, 3, 100.0, 10.0), ("src-a", 4, 0, 100.0, 10.0),
    ]
    net = build_network("appendix", ids, xy, edges, extra_drops=(("not open to passenger", 3),))
    assert net.node_ids == ("a", "b", "c")
    assert set(net.edge_ids) == {"ab", "ba", "bc", "cb", "ca", "ac"}
    assert net.is_strongly_connected()
    rep = net.report.as_dict() if net.report else {}
    assert rep["input_nodes"] == 5 and rep["input_edges"] == 11
    assert rep["dropped_nodes"] == 2 and rep["dropped_edges"] == 5
    assert rep["reasons"] == {"not open to passenger": 3, "outside largest strongly connected component": 2}
    assert net.distance(node_point(0), node_point(2)) == pytest.approx(94.0)


def test_scc_too_small_is_an_input_error() -> None:
    """A one-way chain has no strongly connected component of useful size."""
    edges = [("01", 0, 1, 10.0, 10.0), ("12", 1, 2, 10.0, 10.0)]
    with pytest.raises(InputError, match="chain.*strongly connected"):
        build_network("chain", ["0", "1", "2"], np.zeros((3, 2)), edges, min_scc_nodes=2)


def test_bad_edges_are_input_errors() -> None:
    """Zero lengths and self-loops are refused with the network's name."""
    base = dict(node_ids=("0", "1"), node_xy=np.zeros((2, 2)), edge_ids=("a", "b"),
                edge_speed=np.full(2, 10.0))
    with pytest.raises(InputError, match="'bad'.*length"):
        RoadNetwork(name="bad", edge_from=np.array([0, 1]), edge_to=np.array([1, 0]),
                    edge_length=np.array([0.0, 5.0]), **base)
    with pytest.raises(InputError, match="self-loop"):
        RoadNetwork(name="bad", edge_from=np.array([0, 1]), edge_to=np.array([0, 0]),
                    edge_length=np.array([5.0, 5.0]), **base)
