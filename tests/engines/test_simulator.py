"""The discrete-event simulator: hand-computed runs, invariants under random control, determinism, errors."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from rsopt.baselines.nearest import NearestPolicy
from rsopt.core.errors import InputError, PolicyError
from rsopt.core.metrics import passenger_table, summarize
from rsopt.core.model import Decision, Event, EventKind, Fleet, Objective, Plan, Requests, RunSetup, StateView, Stop
from rsopt.core.network import grid_network, manhattan_grid, node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from tests.support.networks import line_graph
from tests.support.random_runs import RandomPolicy, random_fleet, random_requests


class Scripted:
    """Issues fixed plans at given epochs: ``script[epoch][vehicle] = plan``; otherwise nothing."""

    name = "scripted"
    node_arrival_epochs = False

    def __init__(self, script: dict[int, dict[int, Plan]]) -> None:
        self.script = script
        self.seen: list[tuple[float, tuple[EventKind, ...]]] = []

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        controls = dict(self.script.get(len(self.seen), {}))
        self.seen.append((state.time, tuple(e.kind for e in events)))
        return Decision(controls) if controls else None


def one_request(t: float, o, r) -> Requests:
    return Requests(np.array([t]), (o,), (r,))


def test_single_trip_times_by_hand() -> None:
    """A vehicle 200 m from a request at 10 m/s picks up after 20 s and drops 100 m later after 10 s."""
    net = line_graph(4, length=100.0)
    req = one_request(5.0, node_point(2), node_point(3))
    fleet = Fleet([4], [10.0], (node_point(0),))
    res = simulate(net, fleet, req, NearestPolicy(), Objective(), stop=StopRule(end_time=100.0), check=True)
    p = passenger_table(res)
    assert p.loc[0, "pickup_s"] == pytest.approx(25.0)
    assert p.loc[0, "dropoff_s"] == pytest.approx(35.0)
    assert p.loc[0, "wait_s"] == pytest.approx(20.0)
    assert p.loc[0, "travel_s"] == pytest.approx(10.0)
    assert p.loc[0, "direct_s"] == pytest.approx(10.0)
    kinds = list(res.events["event"])
    assert kinds == ["join", "request", "pickup", "dropoff", "end"]
    assert res.events.iloc[-1]["odometer_m"] == pytest.approx(300.0)


def test_mid_edge_points_and_one_way_streets() -> None:
    """On a one-way line a vehicle ahead of its passenger must go around; mid-edge offsets count exactly."""
    # Ring 0->1->2->3->0 of 100 m edges, one-way.
    from rsopt.core.network import build_network

    edges = [(f"e{a}", a, (a + 1) % 4, 100.0, 10.0) for a in range(4)]
    net = build_network("ring", ["0", "1", "2", "3"], np.zeros((4, 2)), edges)
    o = net.edge_point(0, 30.0)  # on 0->1, 30 m from 0
    r = net.edge_point(0, 80.0)  # further along the same edge
    start = net.edge_point(0, 50.0)  # just past the origin: must go around the ring
    fleet = Fleet([2], [10.0], (start,))
    res = simulate(net, fleet, one_request(0.0, o, r), NearestPolicy(), Objective(), stop=StopRule(end_time=500),
                   check=True)
    p = passenger_table(res)
    assert p.loc[0, "pickup_s"] == pytest.approx((50 + 300 + 30) / 10)
    assert p.loc[0, "travel_s"] == pytest.approx(5.0)


def test_pass_by_dropoff_and_batch_order() -> None:
    """Reaching an onboard destination on the way drops that passenger (A32); equal times batch δ before π."""
    net = line_graph(5, length=100.0)
    # Passenger 0 from node 1 to node 2; passenger 1 from node 1 to node 4. Both requested at t=0.
    req = Requests(np.array([0.0, 0.0]), (node_point(1), node_point(1)), (node_point(2), node_point(4)))
    fleet = Fleet([4], [10.0], (node_point(0),))
    script = {
        0: {0: (Stop.pick(0), Stop.pick(1))},
        2: {0: (Stop.drop(1), Stop.drop(0))},  # asks for 1 first; passing node 2 drops 0 anyway
    }
    pol = Scripted(script)
    res = simulate(net, fleet, req, pol, Objective(), stop=StopRule(end_time=100), check=True)
    p = passenger_table(res).set_index("passenger")
    assert p.loc[0, "pickup_s"] == pytest.approx(10.0) and p.loc[1, "pickup_s"] == pytest.approx(10.0)
    assert p.loc[0, "dropoff_s"] == pytest.approx(20.0)
    assert p.loc[1, "dropoff_s"] == pytest.approx(40.0)
    # The second pickup at node 1 follows the first as a zero-length leg: a second batch at t=10.
    assert pol.seen[0] == (0.0, (EventKind.JOIN, EventKind.REQUEST, EventKind.REQUEST))
    assert pol.seen[1] == (10.0, (EventKind.PICKUP,)) and pol.seen[2] == (10.0, (EventKind.PICKUP,))
    ev = res.events[res.events["event"].isin(["pickup", "dropoff"])]
    assert list(ev["passenger"]) == [0, 1, 0, 1]


def test_same_time_events_are_processed_in_spec_order() -> None:
    """Within one time, a drop-off precedes a request in the batch handed to the policy (A35)."""
    net = line_graph(3, length=100.0)
    req = Requests(np.array([0.0, 10.0]), (node_point(0), node_point(2)), (node_point(1), node_point(0)))
    fleet = Fleet([4], [10.0], (node_point(0),))
    pol = Scripted({0: {0: (Stop.pick(0),)}})
    res = simulate(net, fleet, req, _DropAfterPick(pol), Objective(), stop=StopRule(end_time=50), check=True)
    batches = {t: kinds for t, kinds in pol.seen}
    assert batches[10.0] == (EventKind.DROPOFF, EventKind.REQUEST)
    assert str(res.end_reason) == "no more events" and res.end_time == 50


class _DropAfterPick:
    """Wraps a scripted policy, adding ``drop i`` after each pickup."""

    name = "drop-after-pick"
    node_arrival_epochs = False

    def __init__(self, inner: Scripted) -> None:
        self.inner = inner

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        d = self.inner.decide(state, events)
        controls = dict(d.controls) if d else {}
        for e in events:
            if e.kind is EventKind.PICKUP:
                controls[e.vehicle] = (Stop.drop(e.passenger),)
        return Decision(controls)


@pytest.mark.parametrize(("seeds", "events"), [
    pytest.param(range(12), 25_000, id="12-seeds"),
    pytest.param(range(48), 100_000, id="48-seeds", marks=pytest.mark.slow),
])
def test_random_control_keeps_every_invariant(seeds: range, events: int) -> None:
    """Random networks, fleets, demand and arbitrary valid controls, with checks on: 12 seeds (every
    combination of the seed's network kind, leaving vehicles and speed noise, twice) in the default run,
    48 seeds and 100,000+ events in the slow one."""
    total = 0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        net = grid_network(int(rng.integers(2, 6)), int(rng.integers(2, 6)), float(rng.uniform(50, 200))) \
            if seed % 2 == 0 else manhattan_grid(int(rng.integers(2, 5)), int(rng.integers(2, 6)))
        fleet = random_fleet(net, rng, int(rng.integers(3, 13)), leave=seed % 3 == 0)
        req = random_requests(net, rng, int(rng.integers(400, 1000)), 8000.0)
        pol = RandomPolicy(seed, node_arrival_epochs=seed % 2 == 1)
        res = simulate(net, fleet, req, pol, Objective(), stop=StopRule(end_time=9000.0), seed=seed, check=True,
                       speed_factor_sigma=0.1 * (seed % 3 == 2))
        ev = res.events
        total += len(ev)
        _check_log(res)
    assert total >= events, total


def _check_log(res) -> None:
    """Invariants read back from the log: times ordered, w and y consistent, loads within capacity."""
    ev = res.events
    assert np.all(np.diff(ev["time"].to_numpy()) >= 0)
    p = passenger_table(res)
    done = p[p["status"] == "delivered"]
    assert np.all(done["request_s"] <= done["pickup_s"]) and np.all(done["pickup_s"] <= done["dropoff_s"])
    assert np.allclose(done["wait_s"], done["pickup_s"] - done["request_s"])
    veh = ev[ev["vehicle"] >= 0]
    cap = res.fleet.capacity[veh["vehicle"].to_numpy()]
    assert np.all((veh["load"] >= 0) & (veh["load"] <= cap))
    leaves = ev[ev["event"] == "leave"]
    assert np.all(leaves["load"] == 0)
    # Each passenger: one request, then at most one pickup, then at most one drop-off, in that order.
    pe = ev[ev["event"].isin(["request", "pickup", "dropoff"])]
    counts = pe.groupby(["passenger", "event"]).size().unstack(fill_value=0)
    assert (counts["request"] == 1).all()
    assert (counts.get("pickup", 0) <= 1).all() and (counts.get("dropoff", 0) <= counts.get("pickup", 0)).all()
    first = pe.groupby("passenger")["event"].first()
    assert (first == "request").all()


def test_same_seed_same_log() -> None:
    """The same inputs and seed give an identical event log and passenger table."""
    def once():
        rng = np.random.default_rng(7)
        net = grid_network(4, 4, 100.0)
        fleet = random_fleet(net, rng, 4)
        req = random_requests(net, rng, 60, 2000.0)
        return simulate(net, fleet, req, RandomPolicy(3, True), Objective(), stop=StopRule(end_time=2500),
                        seed=5, speed_factor_sigma=0.1)

    a, b = once(), once()
    assert a.events.equals(b.events)
    assert passenger_table(a).to_csv() == passenger_table(b).to_csv()


class _Bad:
    name = "bad"
    node_arrival_epochs = False

    def __init__(self, controls: dict[int, Plan]) -> None:
        self.controls = controls

    def start(self, setup: RunSetup) -> None:
        pass

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        return Decision(self.controls)


@pytest.mark.parametrize(
    ("controls", "message"),
    [
        ({5: (Stop.pick(0),)}, "vehicle 5, which is not in service"),
        ({0: (Stop.pick(2),)}, "pick 2, who is not waiting"),
        ({0: (Stop.pick(0),), 1: (Stop.pick(0),)}, "both plan pick 0"),
        ({0: (Stop.drop(0),)}, "drop 0, who is not on board"),
        ({0: (Stop.pick(0), Stop.pick(0))}, "twice in its plan"),
        ({0: (Stop.pick(0), Stop.pick(1))}, "exceeds capacity 1"),
        ({0: (Stop.pick(9),)}, "passenger 9 does not exist"),
    ],
    ids=["vehicle-not-in-service", "pick-not-waiting", "pick-in-two-plans", "drop-not-on-board", "stop-twice",
         "over-capacity", "no-such-passenger"],
)
def test_invalid_controls_name_policy_and_control(controls, message) -> None:
    """Invalid controls raise a PolicyError naming the policy and the control."""
    net = line_graph(3, length=100.0)
    req = Requests(np.array([0.0, 0.0, 50.0]), (node_point(1),) * 3, (node_point(2),) * 3)
    fleet = Fleet([1, 1], [10.0, 10.0], (node_point(0), node_point(2)))
    with pytest.raises(PolicyError, match=message) as info:
        simulate(net, fleet, req, _Bad(controls), Objective(), stop=StopRule(end_time=10.0))
    assert "policy 'bad'" in str(info.value)


def test_zero_vehicles_and_no_requests_end_cleanly() -> None:
    """A run with no vehicles or no requests ends with a note, not a crash."""
    net = line_graph(3, length=100.0)
    req = one_request(0.0, node_point(0), node_point(2))
    res = simulate(net, Fleet([], [], ()), req, NearestPolicy(), Objective(), stop=StopRule(deliveries=5))
    assert "no vehicles" in res.notes[0]
    s = summarize(res)
    assert s["waiting_at_end"] == 1 and s["WS"] is None
    res = simulate(net, Fleet([4], [10.0], (node_point(0),)), Requests(np.zeros(0), (), ()), NearestPolicy(),
                   Objective(), stop=StopRule(end_time=10.0))
    assert "no requests" in res.notes[0]


def test_delivery_stop_rule_measures_after_warmup() -> None:
    """With K deliveries after a warm-up, the run stops at the K-th and measures exactly those."""
    net = grid_network(5, 5, 100.0)
    rng = np.random.default_rng(0)
    req = random_requests(net, rng, 200, 4000.0)
    fleet = random_fleet(net, rng, 5)
    res = simulate(net, fleet, req, NearestPolicy(), Objective(), stop=StopRule(deliveries=10, warmup=600.0),
                   check=True)
    p = passenger_table(res)
    m = p[p["measured"]]
    assert len(m) == 10
    assert m["dropoff_s"].min() >= 600.0
    assert res.end_time == pytest.approx(m["dropoff_s"].max())
    before = p[(p["status"] == "delivered") & ~p["measured"]]
    assert (before["dropoff_s"] < 600.0).all()


def test_bad_inputs_are_input_errors() -> None:
    """Points off the network, tiny components and bad stop rules are refused in one line."""
    with pytest.raises(InputError, match="strongly connected component has 1 junctions"):
        line_graph(3, length=100.0, two_way=False)
    with pytest.raises(InputError):
        StopRule()
    with pytest.raises(InputError, match="warm-up"):
        StopRule(end_time=10.0, warmup=20.0)
    net = line_graph(3, length=100.0)
    fleet = Fleet([4], [10.0], (node_point(0),))
    bad = one_request(0.0, node_point(7), node_point(0))
    with pytest.raises(InputError, match="origin 0"):
        simulate(net, fleet, bad, NearestPolicy(), Objective(), stop=StopRule(end_time=10.0))
    with pytest.raises(InputError, match="capacity"):
        Fleet([0], [10.0], (node_point(0),))
    with pytest.raises(InputError, match="omega"):
        Objective(omega=1.5)
    with pytest.raises(InputError, match="non-decreasing"):
        Requests(np.array([5.0, 1.0]), (node_point(0),) * 2, (node_point(1),) * 2)


def test_metrics_by_hand() -> None:
    """WS, the three occupancy readings and empty distance match a hand computation."""
    net = line_graph(5, length=100.0)
    # Vehicle at 0. Passenger 0: 1->3, passenger 1: 2->4, both at t=0; picks 0 then 1, drops 0 then 1.
    req = Requests(np.array([0.0, 0.0]), (node_point(1), node_point(2)), (node_point(3), node_point(4)))
    fleet = Fleet([4], [10.0], (node_point(0),))
    pol = _DropAfterPick(Scripted({0: {0: (Stop.pick(0), Stop.pick(1))}}))

    class Seq(_DropAfterPick):
        def decide(self, state, events):
            d = self.inner.decide(state, events)
            if d:
                return d
            v = state.vehicles[0]
            drops = tuple(Stop.drop(i) for i in v.onboard)
            return Decision({0: v.plan + tuple(s for s in drops if s not in v.plan)})

    obj = Objective(omega=0.25, w_max=100.0, y_max=200.0)
    res = simulate(net, fleet, req, Seq(pol.inner), obj, stop=StopRule(end_time=100.0), check=True)
    p = passenger_table(res).set_index("passenger")
    # t: pick0 @10, pick1 @20, drop0 @30, drop1 @40.
    assert list(p["pickup_s"]) == pytest.approx([10.0, 20.0])
    assert list(p["dropoff_s"]) == pytest.approx([30.0, 40.0])
    s = summarize(res)
    w_bar, y_bar = (10 + 20) / 2, (20 + 20) / 2
    assert s["WS"] == pytest.approx(0.25 / 100 * w_bar + 0.75 / 200 * y_bar)
    assert s["W_min"]["mean"] == pytest.approx(w_bar / 60)
    # Loads: 0 on [0,10), 1 on [10,20), 2 on [20,30), 1 on [30,40), 0 on [40,100].
    occ = s["occupancy"]
    assert occ["occupied_time_avg"] == pytest.approx((10 + 20 + 10) / 30)
    assert occ["all_time_avg"] == pytest.approx(40 / 100)
    assert occ["per_passenger_ride_avg"] == pytest.approx(((10 * 1 + 10 * 2) / 20 + (10 * 2 + 10 * 1) / 20) / 2)
    assert s["distance_km"]["total"] == pytest.approx(0.4)
    assert s["distance_km"]["empty"] == pytest.approx(0.1)
    # The identity of docs/simulator.md, Invariants: Σ[μ_w(T−w)+μ_y(T−y)] = n(μ_w+μ_y)T − n·WS.
    n, T = 2, obj.horizon_T
    lhs = sum(obj.mu_w * (T - w) + obj.mu_y * (T - y) for w, y in zip(p["wait_s"], p["travel_s"], strict=True))
    assert lhs == pytest.approx(n * (obj.mu_w + obj.mu_y) * T - n * s["WS"])
    assert math.isfinite(s["wall"]["run_s"])


def test_two_passengers_with_one_mid_edge_destination_both_leave() -> None:
    """Two riders bound for the same mid-edge point are both dropped there, whichever is the target."""
    net = line_graph(4, length=100.0)
    o, r = node_point(1), net.edge_point(net.edge_index("2to3"), 40.0)
    req = Requests(np.array([0.0, 0.0]), (o, o), (r, r))
    fleet = Fleet([4], [10.0], (node_point(0),))
    # Drop the lower id first: its drop-off settles the vehicle at r, where the other must leave too.
    pol = Scripted({0: {0: (Stop.pick(0), Stop.pick(1))}, 2: {0: (Stop.drop(0), Stop.drop(1))}})
    res = simulate(net, fleet, req, pol, Objective(), stop=StopRule(end_time=200.0), check=True)
    p = passenger_table(res).set_index("passenger")
    assert (p["status"] == "delivered").all()
    assert list(p["dropoff_s"]) == pytest.approx([24.0, 24.0])


def test_leaving_vehicle_drops_its_riders_and_picks_no_one() -> None:
    """A leave requested while carrying passengers cancels the vehicle's pickups; it leaves at the last drop."""
    net = line_graph(5, length=100.0)
    req = Requests(np.array([0.0, 0.0]), (node_point(1), node_point(4)), (node_point(2), node_point(0)))
    fleet = Fleet([4], [10.0], (node_point(0),), leave_time=[15.0])
    pol = Scripted({0: {0: (Stop.pick(0),)}, 1: {0: (Stop.pick(1), Stop.drop(0))}})
    res = simulate(net, fleet, req, pol, Objective(), stop=StopRule(end_time=200.0), check=True)
    ev = res.events
    assert list(ev[ev["event"].isin(["pickup", "dropoff", "leave"])]["event"]) == ["pickup", "dropoff", "leave"]
    leave = ev[ev["event"] == "leave"].iloc[0]
    assert leave["time"] == pytest.approx(20.0) and leave["load"] == 0
    assert passenger_table(res).set_index("passenger").loc[1, "status"] == "waiting"
