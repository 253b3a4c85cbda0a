"""The tables kept from decision to decision equal tables made afresh.

Two caches make a decision at city scale cost what changed rather than the whole fleet: the engine hands
a standing vehicle's unchanged :class:`~rsopt.core.model.VehicleView` again (the very object), and RHC's
:class:`~rsopt.solvers.rhc.context.FleetTable` re-reads only the vehicles whose view is a new object. Here every
decision of whole runs (with and without service limits) compares the engine's view with one built without
the cache, and the context made with the kept table with a fresh one; and a table updated through random
changes of a fleet equals a table read once.
"""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest

from rsopt import instances
from rsopt.core.metrics import passenger_table
from rsopt.core.model import NO_LIMITS, Objective, ServiceLimits, StateView, Stop, VehicleView
from rsopt.core.network import Point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import Simulator
from rsopt.solvers.rhc import CHOSEN, make_rhc
from rsopt.solvers.rhc.context import Context, FleetTable, make_context

OBJ = Objective()


def _same_context(a: Context, b: Context) -> None:
    assert a.net is b.net
    for f in dataclasses.fields(Context):
        if f.name == "net":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y, equal_nan=True), f.name
        elif dataclasses.is_dataclass(x) and not isinstance(x, type):  # Ends
            for g in dataclasses.fields(x):
                assert np.array_equal(getattr(x, g.name), getattr(y, g.name)), f"{f.name}.{g.name}"
        else:
            assert x == y, f.name


class _CheckedSimulator(Simulator):
    """The engine, checking at every decision its view against one built without the standing-vehicle cache."""

    def _view(self, t: float) -> StateView:
        view = super()._view(t)
        for v in self.veh:
            if v.active:
                pos, _ = self._position(v, t)
                fresh = VehicleView(v.id, pos, len(v.onboard), v.capacity, v.speed, tuple(v.onboard),
                                    tuple(v.plan), v.leaving)
                assert view.vehicles[v.id] == fresh, (t, v.id)
        assert list(view.vehicles) == [v.id for v in self.veh if v.active]
        return view


class _CheckedRHC:
    """``rhc``, checking at every decision the context its kept fleet table makes against a fresh one."""

    def __init__(self, deadlines: bool) -> None:
        self.inner = make_rhc()
        self.name, self.node_arrival_epochs = self.inner.name, self.inner.node_arrival_epochs
        self.deadlines = deadlines
        self.table = FleetTable()
        self.reused = 0

    def start(self, setup: object) -> None:
        self.inner.start(setup)  # type: ignore[arg-type]

    def decide(self, state: StateView, events: object) -> object:
        before = list(self.table.views)
        kept = make_context(state, CHOSEN, OBJ, deadlines=self.deadlines, cache=self.table)
        self.reused += sum(v is w for v, w in zip(before, self.table.views, strict=False))
        _same_context(kept, make_context(state, CHOSEN, OBJ, deadlines=self.deadlines))
        return self.inner.decide(state, events)  # type: ignore[arg-type]


@pytest.mark.parametrize("limits", [NO_LIMITS, ServiceLimits(300.0, 600.0)], ids=["no-limits", "limits"])
def test_cached_tables_equal_fresh_ones_in_a_run(limits: ServiceLimits) -> None:
    inst = instances.get("nyc-10x10")
    fleet = inst.make_fleet(3, vehicles=30)
    requests = inst.make_requests(3, rate_per_min=12.0, until_s=900.0)
    policy = _CheckedRHC(limits.active)
    res = _CheckedSimulator(inst.network, fleet, requests, policy, OBJ, stop=StopRule(end_time=600.0), seed=3,
                            limits=limits).run()  # type: ignore[arg-type]
    assert len(res.decisions) > 50
    assert policy.reused > 0  # the cache was used: standing vehicles kept their view
    plain = Simulator(inst.network, fleet, requests, make_rhc(), OBJ, stop=StopRule(end_time=600.0), seed=3,
                      limits=limits).run()
    assert passenger_table(res).equals(passenger_table(plain))


def _random_view(rng: random.Random, j: int, net_edges: int) -> VehicleView:
    cap = rng.randint(1, 4)
    onboard = tuple(sorted(rng.sample(range(100 * j, 100 * j + 50), rng.randint(0, cap))))
    pos = Point(-1, rng.randrange(net_edges), rng.uniform(0.5, 5.0)) if rng.random() < 0.7 else Point(
        rng.randrange(50), -1, 0.0)
    plan = tuple(Stop.drop(i) for i in onboard[: rng.randint(0, len(onboard))])
    if rng.random() < 0.3:
        plan = (Stop.pick(rng.randrange(10_000, 10_100)),) + plan
    return VehicleView(j, pos, len(onboard), cap, rng.uniform(5.0, 15.0), onboard, plan, rng.random() < 0.1)


def _table_rows(t: FleetTable) -> tuple[object, ...]:
    return (t.vids, t.load.tolist(), t.cap.tolist(), t.speed.tolist(), t.leaving.tolist(), t.n_onb.tolist(),
            t.node.tolist(), t.edge.tolist(), t.offset.tolist(), t.target_kind.tolist(), t.target_pid.tolist(),
            t.pos, t.riders, t.target)


@pytest.mark.parametrize("seed", range(5))
def test_fleet_table_after_random_changes_equals_a_fresh_one(seed: int) -> None:
    rng = random.Random(seed)
    net = instances.get("nyc-10x10").network
    views = {j: _random_view(rng, j, net.n_edges) for j in range(20)}
    kept = FleetTable()
    for _ in range(40):
        for j in rng.sample(sorted(views), rng.randint(0, 5)):  # some vehicles change, others keep their view
            views[j] = _random_view(rng, j, net.n_edges)
        if rng.random() < 0.2:  # a vehicle joins or leaves
            j = rng.randrange(25)
            if j in views:
                del views[j]
            else:
                views[j] = _random_view(rng, j, net.n_edges)
        state = StateView(0.0, net, dict(sorted(views.items())), {}, {})
        assert _table_rows(kept.update(state)) == _table_rows(FleetTable().update(state))
