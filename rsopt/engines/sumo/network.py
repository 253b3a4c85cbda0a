"""SUMO's network of a run: the file SUMO drives on, the network the policy plans on, and the maps between them.

The file is the instance's own SUMO network cut to the instance's edges, or one generated from its
junction and edge lists. With ``turns`` the policy plans on the connection-aware (turn-expanded)
graph of that file, and the instance's points are moved onto it (:class:`PointMap`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from rsopt.core.network import Point, RoadNetwork, node_point
from rsopt.engines.sumo.netfile import connection_network, edge_lengths
from rsopt.engines.sumo.tools import netconvert

#: Edge speed written for generated networks whose edges have no speed limit (50 km/h).
DEFAULT_SPEED_MPS = 13.89


@dataclass(frozen=True, eq=False)
class SumoNetwork:
    """The SUMO network file of a run and the network the policy plans on, with the maps between them."""

    net_file: Path
    network: RoadNetwork
    turns: bool
    via: Mapping[str, str]  # internal lane id -> connection edge id (turns only)
    #: SUMO's length over the planning network's, per edge index, where they differ (junction-level
    #: plans on a cut file: netconvert's cut recomputes junction shapes).
    scale: Mapping[int, float] = field(default_factory=dict)
    #: Internal lanes after the first of a turn (split at an internal junction): the connection edge
    #: and the meters of internal lane before them (turns only).
    via_after: Mapping[str, tuple[str, float]] = field(default_factory=dict)

    def sumo_place(self, p: Point) -> tuple[str, float]:
        """The SUMO edge and position of a point (a junction: the end of an edge into it)."""
        net = self.network
        if p.edge >= 0:
            return net.edge_ids[p.edge], float(p.offset) * self.scale.get(p.edge, 1.0)
        if self.turns:
            nid = net.node_ids[p.node]
            edge_id, side = nid.rsplit("/", 1)
            return edge_id, float(net.edge_length[net.edge_index(edge_id)]) if side == "1" else 0.0
        incoming = [e for e in range(net.n_edges) if int(net.edge_to[e]) == p.node]
        e = max(incoming, key=lambda k: (float(net.edge_length[k]), -k))
        return net.edge_ids[e], float(net.edge_length[e]) * self.scale.get(e, 1.0)

    def head_node(self, edge: int) -> int:
        return int(self.network.edge_to[edge])



def write_network(base: RoadNetwork, source: Path | None, folder: Path) -> Path:
    """SUMO's network for ``base``: ``source`` cut to the edges of ``base``, or one generated from it.

    A generated network has one lane per edge, the edges' lengths and speed limits, and SUMO's default
    junctions (priority, turnarounds allowed, internal lanes).
    """
    out = folder / "net.net.xml"
    if source is not None:
        keep = folder / "keep-edges.txt"
        keep.write_text("\n".join(base.edge_ids) + "\n")
        return netconvert(["-s", str(source), "--keep-edges.input-file", str(keep), "-o", str(out), "--no-warnings"],
                          out, what=f"network file {str(source)!r}")
    nodes, edges = ET.Element("nodes"), ET.Element("edges")
    for nid, (x, y) in zip(base.node_ids, base.node_xy, strict=True):
        ET.SubElement(nodes, "node", id=nid, x=f"{x:.3f}", y=f"{y:.3f}")
    for e, eid in enumerate(base.edge_ids):
        speed = float(base.edge_speed[e])
        attrs = {"id": eid, "from": base.node_ids[int(base.edge_from[e])],
                 "to": base.node_ids[int(base.edge_to[e])], "numLanes": "1",
                 "speed": f"{speed if math.isfinite(speed) else DEFAULT_SPEED_MPS:.3f}",
                 "length": f"{float(base.edge_length[e]):.3f}"}
        if base.edge_shapes is not None and len(base.edge_shapes[e]) > 2:
            attrs["shape"] = " ".join(f"{x:.3f},{y:.3f}" for x, y in base.edge_shapes[e])
        ET.SubElement(edges, "edge", attrs)
    ET.ElementTree(nodes).write(folder / "plain.nod.xml")
    ET.ElementTree(edges).write(folder / "plain.edg.xml")
    return netconvert(["-n", str(folder / "plain.nod.xml"), "-e", str(folder / "plain.edg.xml"), "-o", str(out),
                       "--no-warnings"], out, what=f"network {base.name!r} (generated)")


def sumo_network(base: RoadNetwork, source: Path | None, folder: Path, *, turns: bool) -> SumoNetwork:
    """Write SUMO's network for ``base`` and build the network the policy plans on."""
    net_file = write_network(base, source, folder)
    if not turns:
        lengths = edge_lengths(net_file)
        scale = {e: lengths[eid] / float(base.edge_length[e]) for e, eid in enumerate(base.edge_ids)
                 if eid in lengths and abs(lengths[eid] - float(base.edge_length[e])) > 1e-6}
        return SumoNetwork(net_file, base, False, {}, MappingProxyType(scale))
    net, via, after = connection_network(net_file, name=base.name)
    return SumoNetwork(net_file, net, True, via, via_after=after)


class PointMap:
    """Points of the instance's network on the planning network; ends SUMO cannot use are moved."""

    def __init__(self, base: RoadNetwork, sn: SumoNetwork) -> None:
        self.base, self.sn = base, sn
        net = sn.network
        self.normal = [e for e in range(net.n_edges) if "->" not in net.edge_ids[e]]
        mids = []
        for e in self.normal:
            a, b = net.node_xy[int(net.edge_from[e])], net.node_xy[int(net.edge_to[e])]
            mids.append((a + b) / 2)
        self.mid = np.array(mids, dtype=np.float64).reshape(-1, 2)
        self.moved = 0
        self.edge_of = {eid: e for e, eid in enumerate(net.edge_ids)}
        self.node_of = {nid: n for n, nid in enumerate(net.node_ids)}

    def __call__(self, p: Point) -> Point:
        base, net = self.base, self.sn.network
        if not self.sn.turns:
            return p
        if p.edge >= 0:
            k = self.edge_of.get(base.edge_ids[p.edge])
            if k is not None:  # netconvert's cut may change lengths a little: keep the relative offset
                return net.edge_point(k, p.offset * float(net.edge_length[k]) / float(base.edge_length[p.edge]))
        else:
            for e in range(base.n_edges):
                if int(base.edge_to[e]) == p.node and f"{base.edge_ids[e]}/1" in self.node_of:
                    return node_point(self.node_of[f"{base.edge_ids[e]}/1"])
            for e in range(base.n_edges):
                if int(base.edge_from[e]) == p.node and f"{base.edge_ids[e]}/0" in self.node_of:
                    return node_point(self.node_of[f"{base.edge_ids[e]}/0"])
        # Not on an edge SUMO can reach and leave: the middle of the nearest one that it can.
        self.moved += 1
        xy = base.point_xy(p)
        k = self.normal[int(np.argmin(((self.mid - xy) ** 2).sum(axis=1)))]
        return net.edge_point(k, float(net.edge_length[k]) / 2)

