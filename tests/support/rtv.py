"""Random small batches for rtv: states with tight limits on a 3x3 grid, and limits that bind."""

from __future__ import annotations

import numpy as np

from rsopt.baselines.rtv import RTVParams
from rsopt.core.model import PassengerView, StateView, VehicleView
from rsopt.core.network import RoadNetwork, grid_network
from tests.support.insertion import D, state
from tests.support.networks import quarter_point

GRID = grid_network(3, 3, 100.0)


def random_state(rng: np.random.Generator, net: RoadNetwork = GRID) -> StateView:
    """1-3 vehicles (capacity 1-3, riders with plans of their drops), 1-4 waiting requests, tight limits."""
    t = 100.0
    vehicles, board = [], []
    pid = 100
    for j in range(int(rng.integers(1, 4))):
        cap = int(rng.integers(1, 4))
        load = int(rng.integers(0, min(cap, 2) + 1))
        on = list(range(pid, pid + load))
        pid += load
        for i in on:
            pick = t - float(rng.integers(0, 60))
            board.append(PassengerView(i, pick - float(rng.integers(0, 60)), quarter_point(net, rng),
                                       quarter_point(net, rng), j, pick))
        plan = tuple(D(i) for i in rng.permutation(on).tolist())
        vehicles.append(VehicleView(j, quarter_point(net, rng), load, cap, float(rng.choice([5.0, 10.0])),
                                    tuple(on), plan))
    wait = [PassengerView(i, t - float(rng.integers(0, 120)), quarter_point(net, rng), None)
            for i in range(int(rng.integers(1, 5)))]
    return state(net, vehicles, wait, board, t=t)


def random_params(rng: np.random.Generator) -> RTVParams:
    """Limits that bind often on the 3x3 grid (100 m blocks, 5-10 m/s)."""
    return RTVParams(max_wait_s=float(rng.choice([60.0, 150.0, 300.0])),
                     max_delay_s=float(rng.choice([60.0, 150.0, 600.0])), max_vehicles=100, max_requests=100,
                     max_trips=None,
                     exact_size=3)
