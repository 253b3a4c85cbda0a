"""SUMO inputs: a small hand-made scenario on a 4x4 grid and a synthetic OpenStreetMap grid."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rsopt.core.model import Fleet, Requests
from rsopt.core.network import RoadNetwork, grid_network

GRID = grid_network(4, 4, 150.0, name="grid-4")


@dataclass(frozen=True, eq=False)
class SmallScenario:
    """Three taxis on a 4x4 grid and six requests in the first four minutes (fixed, not seeded)."""

    name: str = "sumo-small"
    network: RoadNetwork = GRID
    rate_per_min: float = 1.5
    warmup_s: float = 0.0
    deliveries: int | None = None
    end_time_s: float | None = 1500.0
    sumo_net: Path | None = None

    def make_fleet(self, seed: int, vehicles: int | None = None, capacity: int | None = None) -> Fleet:
        net = self.network
        starts = tuple(net.edge_point(net.edge_index(e), 75.0) for e in ("0to1", "10to11", "15to14")[: vehicles or 3])
        return Fleet(np.full(len(starts), capacity or 2), np.full(len(starts), 10.0), starts)

    def make_requests(self, seed: int, rate_per_min: float | None = None, until_s: float | None = None) -> Requests:
        net = self.network
        trips = [("1to2", 40.0, "14to13", 60.0), ("4to8", 30.0, "3to7", 100.0), ("9to5", 70.0, "2to1", 20.0),
                 ("12to13", 90.0, "6to10", 50.0), ("7to6", 120.0, "8to9", 75.0), ("11to15", 75.0, "4to0", 60.0)]
        times = np.array([5.0, 20.5, 60.0, 90.0, 150.0, 240.0])
        o = tuple(net.edge_point(net.edge_index(a), x) for a, x, _, _ in trips)
        d = tuple(net.edge_point(net.edge_index(b), y) for _, _, b, y in trips)
        return Requests(times, o, d, source="hand-made")

    def summary(self) -> dict[str, Any]:
        return {"name": self.name}


def grid_osm(n: int = 5, lon0: float = -83.75, lat0: float = 42.27, step: float = 0.0015) -> str:
    """A synthetic OSM file: an n x n grid of residential streets, column 2 one-way, and a footway.

    Rows and columns carry different names, so ``--geometry.remove`` keeps the corner junctions (two
    streets meet there) instead of merging their edges.
    """
    def nid(r: int, c: int) -> int:
        return 1 + r * n + c

    nodes = [
        f'<node id="{nid(r, c)}" version="1" lat="{lat0 + r * step:.7f}" lon="{lon0 + c * step:.7f}"/>'
        for r in range(n) for c in range(n)
    ]
    ways, wid = [], 100
    for r in range(n):
        refs = "".join(f'<nd ref="{nid(r, c)}"/>' for c in range(n))
        ways.append(f'<way id="{wid}" version="1">{refs}<tag k="highway" v="residential"/>'
                    f'<tag k="name" v="Row {r}"/></way>')
        wid += 1
    for c in range(n):
        refs = "".join(f'<nd ref="{nid(r, c)}"/>' for r in range(n))
        oneway = '<tag k="oneway" v="yes"/>' if c == 2 else ""
        ways.append(f'<way id="{wid}" version="1">{refs}<tag k="highway" v="residential"/>'
                    f'<tag k="name" v="Column {c}"/>{oneway}</way>')
        wid += 1
    ways.append(f'<way id="{wid}" version="1"><nd ref="{nid(0, 0)}"/><nd ref="{nid(1, 1)}"/>'
                '<tag k="highway" v="footway"/></way>')
    body = "\n".join(nodes + ways)
    return f'<?xml version="1.0" encoding="UTF-8"?>\n<osm version="0.6" generator="rsopt-test">\n{body}\n</osm>\n'
