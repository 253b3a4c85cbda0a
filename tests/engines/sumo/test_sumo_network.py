"""The SUMO adapter: SUMO networks, OpenStreetMap through netconvert, and their bad-input errors."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from rsopt.core.errors import InputError
from rsopt.core.network import node_point
from rsopt.engines.sumo.netfile import load_network, read_osm_network, read_sumo_network
from rsopt.instances.registry import AA_NET, DATA, MIDTOWN_NET
from rsopt.instances.tlc import project
from tests.support.sumo import grid_osm

sumolib = pytest.importorskip("sumolib")


def write_net(path: Path, junctions: dict[str, tuple[float, float]], edges: list[tuple], internal: bool = True) -> Path:
    """A minimal SUMO network file: ``edges`` rows are ``(id, from, to, length, speed, allow)``."""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50">',
        '    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,300.00,300.00" '
        'origBoundary="0.00,0.00,300.00,300.00" projParameter="!"/>',
    ]
    if internal:
        lines.append('    <edge id=":A_0" function="internal"><lane id=":A_0_0" index="0" speed="5.00" '
                     'length="4.00" shape="0.00,0.00 1.00,1.00"/></edge>')
    for eid, f, t, length, speed, allow in edges:
        (x1, y1), (x2, y2) = junctions[f], junctions[t]
        allow_attr = f' allow="{allow}"' if allow else ""
        lines.append(
            f'    <edge id="{eid}" from="{f}" to="{t}" priority="1"><lane id="{eid}_0" index="0"{allow_attr} '
            f'speed="{speed:.2f}" length="{length:.2f}" shape="{x1:.2f},{y1:.2f} {x2:.2f},{y2:.2f}"/></edge>'
        )
    for jid, (x, y) in junctions.items():
        lines.append(
            f'    <junction id="{jid}" type="priority" x="{x:.2f}" y="{y:.2f}" incLanes="" intLanes="" shape=""/>'
        )
    lines.append("</net>")
    path.write_text("\n".join(lines) + "\n")
    return path


SQUARE = {"A": (0.0, 0.0), "B": (100.0, 0.0), "C": (100.0, 100.0), "D": (0.0, 100.0), "E": (200.0, 0.0)}


def square_edges() -> list[tuple]:
    """A two-way square A-B-C-D, a footway A->C, and a one-way dead-end appendix B->E."""
    rows: list[tuple] = []
    for f, t in (("A", "B"), ("B", "C"), ("C", "D"), ("D", "A")):
        rows.append((f"{f}{t}", f, t, 100.0, 13.89, None))
        rows.append((f"{t}{f}", t, f, 100.0, 13.89, None))
    rows[0] = ("AB", "A", "B", 120.0, 8.0, None)  # SUMO's length, not the shape's, is the edge length
    rows.append(("AC", "A", "C", 141.42, 5.0, "pedestrian"))
    rows.append(("BE", "B", "E", 100.0, 13.89, None))
    return rows


def test_hand_network_keeps_passenger_scc(tmp_path: Path) -> None:
    """Internal and pedestrian edges are dropped, the dead-end appendix is cut and reported."""
    path = write_net(tmp_path / "square.net.xml", SQUARE, square_edges())
    net = read_sumo_network(path)
    assert net.name == "square"
    assert sorted(net.node_ids) == ["A", "B", "C", "D"]
    assert len(net.edge_ids) == 8 and "AC" not in net.edge_ids and "BE" not in net.edge_ids
    assert not any(e.startswith(":") for e in net.edge_ids)
    rep = net.report.as_dict() if net.report else {}
    assert rep["input_edges"] == 10 and rep["dropped_edges"] == 2
    assert rep["reasons"] == {"not open to passenger": 1, "outside largest strongly connected component": 1}
    ab = net.edge_index("AB")
    assert net.edge_length[ab] == pytest.approx(120.0)
    assert net.edge_speed[ab] == pytest.approx(8.0)
    a, c = net.node_ids.index("A"), net.node_ids.index("C")
    assert net.distance(node_point(a), node_point(c)) == pytest.approx(200.0)  # A-D-C, not 120 + 100
    assert net.geo is None
    assert net.edge_shapes is not None and np.allclose(net.edge_shapes[ab], [[0, 0], [100, 0]])


def test_gzipped_network_reads_the_same(tmp_path: Path) -> None:
    """A .net.xml.gz file gives the same network as the plain file."""
    plain = write_net(tmp_path / "sq.net.xml", SQUARE, square_edges())
    gz = tmp_path / "sq.net.xml.gz"
    gz.write_bytes(gzip.compress(plain.read_bytes()))
    a, b = read_sumo_network(plain), read_sumo_network(gz)
    assert a.edge_ids == b.edge_ids and np.array_equal(a.dist, b.dist)


def test_cut_keeps_edges_inside(tmp_path: Path) -> None:
    """A cut keeps edges with both ends inside, then the strongly connected part of what is left."""
    path = write_net(tmp_path / "square.net.xml", SQUARE, square_edges())
    net = read_sumo_network(path, keep_xy=lambda xy: xy[:, 1] < 50.0, area="the south side", min_scc_nodes=2)
    assert sorted(net.node_ids) == ["A", "B"]
    assert sorted(net.edge_ids) == ["AB", "BA"]
    reasons = net.report.reasons if net.report else ()
    assert dict(reasons)["outside the south side"] == 6  # BC, CB, CD, DC, DA, AD


def test_chain_network_has_no_useful_component(tmp_path: Path) -> None:
    """A one-way chain of junctions is an InputError naming the file."""
    junctions = {f"J{i}": (100.0 * i, 0.0) for i in range(6)}
    edges = [(f"e{i}", f"J{i}", f"J{i + 1}", 100.0, 10.0, None) for i in range(5)]
    path = write_net(tmp_path / "chain.net.xml", junctions, edges)
    with pytest.raises(InputError, match=r"chain\.net\.xml.*strongly connected component has 1 junctions"):
        read_sumo_network(path)


@pytest.mark.parametrize(
    ("name", "content", "problem"),
    [
        ("truncated.net.xml.gz", gzip.compress(b"<net version='1.20'><edge id='a'", mtime=0)[:20], "not a readable"),
        ("text.net.xml", b"this is not xml at all", "not a readable"),
        ("routes.net.xml", b"<routes></routes>", "no junctions or no edges"),
        ("walk.net.xml", None, "no edge open to passenger"),
    ],
)
def test_corrupt_networks_are_input_errors(tmp_path: Path, name: str, content: bytes | None, problem: str) -> None:
    """Unreadable or empty network files raise a one-line InputError naming the file."""
    path = tmp_path / name
    if content is None:
        walk = [("AB", "A", "B", 100.0, 5.0, "pedestrian"), ("BA", "B", "A", 100.0, 5.0, "pedestrian")]
        write_net(path, SQUARE, walk)
    else:
        path.write_bytes(content)
    with pytest.raises(InputError, match=problem) as err:
        read_sumo_network(path)
    assert name in str(err.value) and "\n" not in str(err.value)


def test_missing_and_unknown_files_are_input_errors(tmp_path: Path) -> None:
    """A missing file and an unknown suffix are InputErrors naming the path."""
    with pytest.raises(InputError, match="nope.net.xml.*no such file"):
        read_sumo_network(tmp_path / "nope.net.xml")
    odd = tmp_path / "map.shp"
    odd.write_text("x")
    with pytest.raises(InputError, match="map.shp.*unknown type"):
        load_network(odd)
    with pytest.raises(InputError, match="nope.osm.*no such file"):
        load_network(tmp_path / "nope.osm")


def test_shipped_ann_arbor_network() -> None:
    """The Ann Arbor file: 768 junctions and 1,996 edges, all passenger; the SCC keeps 1,994 edges."""
    net = read_sumo_network(DATA / AA_NET)
    rep = net.report.as_dict() if net.report else {}
    assert rep["input_nodes"] == 768 and rep["input_edges"] == 1996  # PROVENANCE.md
    assert net.n_edges == 1994 and net.is_strongly_connected()
    assert rep["dropped_edges"] == rep["input_edges"] - net.n_edges
    assert np.all(np.isfinite(net.edge_speed)) and net.geo is not None
    assert net.geo.proj_params.startswith("+proj=utm +zone=17")


def test_shipped_midtown_network_matches_sumolib() -> None:
    """Every kept midtown edge is a non-internal passenger edge with sumolib's ends and length."""
    path = DATA / MIDTOWN_NET
    net = read_sumo_network(path)
    raw = sumolib.net.readNet(str(path))
    rep = net.report.as_dict() if net.report else {}
    assert rep["input_nodes"] == 911 and rep["input_edges"] == 1379  # PROVENANCE.md
    not_car = sum(1 for e in raw.getEdges() if not e.allows("passenger"))
    assert rep["reasons"]["not open to passenger"] == not_car
    assert net.is_strongly_connected()
    for i, eid in enumerate(net.edge_ids):
        e = raw.getEdge(eid)
        assert e.allows("passenger") and e.getFunction() == ""
        assert net.node_ids[net.edge_from[i]] == e.getFromNode().getID()
        assert net.node_ids[net.edge_to[i]] == e.getToNode().getID()
        assert net.edge_length[i] == pytest.approx(e.getLength())
        assert net.edge_speed[i] == pytest.approx(e.getSpeed())


def test_projection_agrees_with_sumolib() -> None:
    """Longitude/latitude land where sumolib's own convertLonLat2XY puts them."""
    path = DATA / MIDTOWN_NET
    net = read_sumo_network(path)
    raw = sumolib.net.readNet(str(path))
    lon = np.array([-73.99, -73.985, -73.97])
    lat = np.array([40.74, 40.75, 40.745])
    xy = project(net, lon, lat)
    for k in range(3):
        assert xy[k] == pytest.approx(raw.convertLonLat2XY(lon[k], lat[k]), abs=1e-3)


def test_osm_through_netconvert(tmp_path: Path) -> None:
    """A synthetic OSM grid becomes a geo-referenced, strongly connected junction graph."""
    osm = tmp_path / "grid.osm.xml"
    osm.write_text(grid_osm())
    net = read_osm_network(osm)
    assert net.name == "grid"
    # 25 junctions; 4 x 5 two-way blocks each way = 80 edges, minus the 4 reverse edges of the one-way column.
    assert net.n_nodes == 25 and net.n_edges == 76
    assert net.is_strongly_connected()
    assert net.geo is not None and "+proj=utm" in net.geo.proj_params
    # OSM node 13 (row 2, column 2) projects onto its junction.
    j = net.node_ids.index("13")
    xy = project(net, np.array([-83.75 + 2 * 0.0015]), np.array([42.27 + 2 * 0.0015]))[0]
    assert np.hypot(*(xy - net.node_xy[j])) < 0.5
    # The one-way column: row 1 -> row 2 is a street, row 2 -> row 1 is not.
    assert np.isfinite(net.dist[net.node_ids.index("8"), j])
    assert net.dist[j, net.node_ids.index("8")] > 150.0


def test_bad_osm_is_an_input_error(tmp_path: Path) -> None:
    """An OSM file netconvert cannot convert raises an InputError naming it."""
    osm = tmp_path / "broken.osm"
    osm.write_text("<osm><node id='1' lat='x'")
    with pytest.raises(InputError, match=r"broken\.osm") as err:
        load_network(osm)
    assert "\n" not in str(err.value)
