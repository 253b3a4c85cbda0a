"""Stop-sequence arithmetic and the greedy insertion heuristic GH: hand-checked cases, queue, simulator runs."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from rsopt.baselines.gh import GreedyInsertionConfig, GreedyInsertionPolicy, best_pick_insertion
from rsopt.baselines.insertion import (
    cheapest_insertion,
    evaluate,
    fill,
    insertion_deltas,
    interleavings,
    sequence_cost,
    stop_table,
)
from rsopt.core.errors import InputError
from rsopt.core.model import (
    Decision,
    Event,
    EventKind,
    Fleet,
    Objective,
    Plan,
    RunSetup,
    StateView,
    StopKind,
)
from rsopt.core.network import RoadNetwork, grid_network, node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from tests.support.insertion import ORACLE, D, P, random_requests, random_state, riding, state, veh, waiting
from tests.support.networks import line_graph, random_point


def gh(net: RoadNetwork, objective: Objective = ORACLE, **cfg: object) -> GreedyInsertionPolicy:
    pol = GreedyInsertionPolicy(GreedyInsertionConfig(**cfg)) if cfg else GreedyInsertionPolicy()
    pol.start(RunSetup(net, Fleet([4], [1.0], (node_point(0),)), objective))
    return pol


def alpha(t: float, *ids: int) -> list[Event]:
    return [Event(t, EventKind.REQUEST, passenger=i) for i in ids]


# ------------------------------------------------------------------------------------- insertion module
def test_arrivals_loads_and_cost_by_hand() -> None:
    """From node 2 at t=1: drop 1 at node 4 (a=3), pick 2 at node 0 (a=7); loads 0 then 1; J = 0.05·3 + 0.05·4."""
    net = line_graph(6)
    s = state(net, [veh(0, 2, onboard=[1], plan=(D(1),))], [waiting(2, 0, phi=3.0)], [riding(1, 4, 0)], t=1.0)
    table = stop_table(s, 0, (D(1), P(2)), ORACLE)
    ev = evaluate(table, np.array([[0, 1], [1, 0]]))
    np.testing.assert_allclose(ev.arrival, [[3.0, 7.0], [3.0, 7.0]])
    np.testing.assert_array_equal(ev.load, [[0, 1], [2, 1]])
    # drop first: 0.05·(3−0) + 0.05·(7−3); pick first: 0.05·(3−3) + 0.05·(7−0).
    np.testing.assert_allclose(ev.cost, [0.35, 0.35])
    assert ev.feasible.tolist() == [True, True]
    assert sequence_cost(table, [0, 1]) == pytest.approx(0.35)


def test_capacity_is_checked_at_every_stop() -> None:
    """With C=1 and one passenger on board, a pick before the drop overloads; after it, it fits."""
    net = line_graph(6)
    s = state(net, [veh(0, 2, onboard=[1], plan=(D(1),), capacity=1)], [waiting(2, 0)], [riding(1, 4, 0)])
    table = stop_table(s, 0, (D(1), P(2)), ORACLE)
    ev = evaluate(table, np.array([[1, 0], [0, 1]]))
    assert ev.feasible.tolist() == [False, True]
    np.testing.assert_array_equal(ev.load, [[2, 1], [0, 1]])


def test_pick_with_unknown_drop_stays_on_board() -> None:
    """Two picks into an empty C=1 vehicle: the first never leaves (destination unknown), so it is infeasible."""
    net = line_graph(6)
    s = state(net, [veh(0, 0, capacity=1)], [waiting(1, 2), waiting(2, 4)])
    table = stop_table(s, 0, (P(1), P(2)), ORACLE)
    assert evaluate(table, np.array([[0, 1]])).feasible.tolist() == [False]
    assert evaluate(table, np.array([[0]])).feasible.tolist() == [True]


def test_drop_of_known_destination_uses_predicted_pickup() -> None:
    """With the destination known at request, ρ̃ is the predicted pickup: pick 1 at node 2 (a=2), drop at 5 (a=5)."""
    net = line_graph(6)
    s = state(net, [veh(0, 0)], [waiting(1, 2, phi=0.0, dest=5)])
    table = stop_table(s, 0, (P(1), D(1)), ORACLE)
    ev = evaluate(table, np.array([[0, 1], [1, 0]]))
    assert ev.feasible.tolist() == [True, False]  # a drop before its pick is not a plan
    assert ev.cost[0] == pytest.approx(0.05 * 2 + 0.05 * 3)


def test_stop_table_rejects_unknown_destination() -> None:
    """A drop needs a known destination; a drop of a passenger neither on board nor picked is refused."""
    net = line_graph(4)
    s = state(net, [veh(0, 0)], [waiting(1, 2)])
    with pytest.raises(InputError, match="no known destination"):
        stop_table(s, 0, (D(1),), ORACLE)
    s2 = state(net, [veh(0, 0)], [waiting(1, 2, dest=3)])
    with pytest.raises(InputError, match="not on board"):
        stop_table(s2, 0, (D(1),), ORACLE)


def test_interleavings_keep_order_earliest_first() -> None:
    """Placing 2 new stops among 1 kept stop: 3 ways, in lexicographic order of the new positions."""
    np.testing.assert_array_equal(interleavings(1, 2), [[-1, -2, 0], [-1, 0, -2], [0, -1, -2]])
    np.testing.assert_array_equal(interleavings(2, 1), [[-1, 0, 1], [0, -1, 1], [0, 1, -1]])
    assert interleavings(0, 1).tolist() == [[-1]]
    seqs = fill(interleavings(2, 1), np.array([5, 6]), np.array([[7], [8]]))
    assert seqs.shape == (2, 3, 3)
    assert seqs[1].tolist() == [[8, 5, 6], [5, 8, 6], [5, 6, 8]]


# ------------------------------------------------------------------------------------- GH, by hand
def test_empty_vehicle() -> None:
    """An empty vehicle at node 0 and a request at node 3: Δ = 0.05·3, plan (pick,)."""
    net = line_graph(6)
    s = state(net, [veh(0, 0)], [waiting(5, 3)])
    pol = gh(net)
    d = pol.decide(s, alpha(0.0, 5))
    assert d is not None and d.kind == "insert-pick"
    assert d.controls == {0: (P(5),)}
    assert d.stats["candidates"] == 1 and d.stats["picks_inserted"] == 1
    choice, _ = best_pick_insertion(s, {0: ()}, 5, ORACLE)
    assert choice is not None and choice.delta == pytest.approx(0.15)


def test_vehicle_mid_edge_makes_no_u_turn() -> None:
    """A vehicle 0.25 along edge 1->0 must reach node 0 first: d = 0.75 + 2 to node 2, Δ = 0.05·2.75."""
    net = line_graph(4)
    e10 = net.edge_index("1to0")
    s = state(net, [veh(0, net.edge_point(e10, 0.25))], [waiting(1, 2)])
    choice, _ = best_pick_insertion(s, {0: ()}, 1, ORACLE)
    assert choice is not None and choice.delta == pytest.approx(0.05 * 2.75)


@pytest.mark.parametrize(
    ("omega", "deltas", "plan"),
    [
        (0.5, [0.30, 0.30], (P(2), D(1))),  # a tie: the earliest position
        (0.95, [0.21, 0.57], (P(2), D(1))),
        (0.05, [0.39, 0.03], (D(1), P(2))),
    ],
    ids=["0.5-tie-pick-first", "0.95-pick-first", "0.05-drop-first"],
)
def test_vehicle_with_passenger_on_board(omega: float, deltas: list[float], plan: Plan) -> None:
    """Vehicle at 2 carrying 1 to node 4; new request at node 0: both orders cost 2 + 4 of someone's time."""
    net = line_graph(6)
    obj = Objective(omega=omega, w_max=10.0, y_max=10.0, horizon_T=100.0)
    s = state(net, [veh(0, 2, onboard=[1], plan=(D(1),))], [waiting(2, 0)], [riding(1, 4, 0)])
    table = stop_table(s, 0, (D(1), P(2)), obj)
    _, delta = insertion_deltas(table, [0], 1)
    np.testing.assert_allclose(delta, deltas, atol=1e-12)
    d = gh(net, obj).decide(s, alpha(0.0, 2))
    assert d is not None and d.controls == {0: plan}


def test_full_vehicle_takes_request_only_after_a_drop() -> None:
    """C=2 and full: position 0 overloads; after drop 1 costs 0.15, after both drops 0.55."""
    net = line_graph(7)
    s = state(net, [veh(0, 3, onboard=[1, 2], plan=(D(1), D(2)), capacity=2)], [waiting(3, 4)],
              [riding(1, 5, 0), riding(2, 0, 0)])
    table = stop_table(s, 0, (D(1), D(2), P(3)), ORACLE)
    _, delta = insertion_deltas(table, [0, 1], 2)
    assert math.isinf(delta[0])
    np.testing.assert_allclose(delta[1:], [0.15, 0.55])
    d = gh(net).decide(s, alpha(0.0, 3))
    assert d is not None and d.controls == {0: (D(1), P(3), D(2))}


def test_vehicle_ties_go_to_lowest_id() -> None:
    """Vehicles at nodes 0 and 4, request at node 2: equal Δ, vehicle 0 wins; at node 3 vehicle 1 does."""
    net = line_graph(5)
    s = state(net, [veh(0, 0), veh(1, 4)], [waiting(7, 2), waiting(8, 3)])
    d = gh(net).decide(s, alpha(0.0, 7))
    assert d is not None and d.controls == {0: (P(7),)}
    s2 = state(net, [veh(0, 0), veh(1, 4)], [waiting(8, 3)])
    d2 = gh(net).decide(s2, alpha(0.0, 8))
    assert d2 is not None and d2.controls == {1: (P(8),)}


def test_two_requests_in_one_batch_are_inserted_in_id_order() -> None:
    """Requests 1 (node 1) and 2 (node 2) at once into one vehicle at 0: 1 first, then 2 after it."""
    net = line_graph(4)
    s = state(net, [veh(0, 0)], [waiting(1, 1), waiting(2, 2)])
    d = gh(net).decide(s, alpha(0.0, 2, 1))
    assert d is not None and d.controls == {0: (P(1), P(2))}
    assert d.stats["picks_inserted"] == 2


def test_assignment_is_never_revised() -> None:
    """Vehicle 0 (node 0) holds pick a at node 5; vehicle 1 sits at 6, closer to a. A new b at node 1 goes to 0
    in front of a (no delay for a), and a stays with vehicle 0."""
    net = line_graph(7)
    s = state(net, [veh(0, 0, plan=(P(10),)), veh(1, 6)], [waiting(10, 5), waiting(11, 1)])
    d = gh(net).decide(s, alpha(0.0, 11))
    assert d is not None and d.controls == {0: (P(11), P(10))}


def test_leaving_vehicle_takes_no_request() -> None:
    """A vehicle that is leaving is skipped even when it is the nearest."""
    net = line_graph(5)
    s = state(net, [veh(0, 0, leaving=True), veh(1, 4)], [waiting(1, 1)])
    d = gh(net).decide(s, alpha(0.0, 1))
    assert d is not None and d.controls == {1: (P(1),)}


def test_drop_inserted_at_pickup() -> None:
    """At t=3 vehicle at node 3 picked up 2 (to node 0) while carrying 1 (to node 5): drop 2 after drop 1,
    Δ 0.35 against 0.45 in front."""
    net = line_graph(6)
    s = state(net, [veh(0, 3, onboard=[1, 2], plan=(D(1),))], [],
              [riding(1, 5, 0, rho=0.0), riding(2, 0, 0, rho=3.0)], t=3.0)
    table = stop_table(s, 0, (D(1), D(2)), ORACLE)
    _, delta = insertion_deltas(table, [0], 1)
    np.testing.assert_allclose(delta, [0.45, 0.35])
    d = gh(net).decide(s, [Event(3.0, EventKind.PICKUP, vehicle=0, passenger=2)])
    assert d is not None and d.kind == "insert-drop"
    assert d.controls == {0: (D(1), D(2))}


def test_fifo_queue() -> None:
    """Two C=1 vehicles are booked; requests 12 and 13 queue in arrival order, and when vehicle 0 frees up the
    older one gets it although 13 would be cheaper; a later request joins the queue behind 13."""
    net = line_graph(7)
    booked = [veh(0, 0, plan=(P(10),), capacity=1), veh(1, 6, plan=(P(11),), capacity=1)]
    w10, w11 = waiting(10, 1), waiting(11, 5)
    pol = gh(net)
    d = pol.decide(state(net, booked, [w10, w11, waiting(12, 4, 1.0)], t=1.0), alpha(1.0, 12))
    assert d is not None and d.controls == {} and d.stats["queued"] == 1
    d = pol.decide(state(net, booked, [w10, w11, waiting(12, 4, 1.0), waiting(13, 2, 2.0)], t=2.0),
                   alpha(2.0, 13))
    assert d is not None and pol.queue == (12, 13)
    # Vehicle 0 delivered passenger 10 at node 2 and is idle.
    freed = [veh(0, 2, capacity=1), booked[1]]
    s = state(net, freed, [w11, waiting(12, 4, 1.0), waiting(13, 2, 2.0)], t=3.0)
    d = pol.decide(s, [Event(3.0, EventKind.DROPOFF, vehicle=0, passenger=10)])
    assert d is not None and d.kind == "retry"
    assert d.controls == {0: (P(12),)} and pol.queue == (13,)
    # A request alone does not retry the queue; it is tried, fails and queues behind 13.
    s = state(net, [veh(0, 2, plan=(P(12),), capacity=1), booked[1]],
              [w11, waiting(12, 4, 1.0), waiting(13, 2, 2.0), waiting(14, 3, 4.0)], t=4.0)
    d = pol.decide(s, alpha(4.0, 14))
    assert d is not None and d.stats["retried"] == 0 and pol.queue == (13, 14)


def test_retry_events_are_configurable() -> None:
    """With the paper's retry rule (δ only) a pickup does not retry the queue; by default it does."""
    net = line_graph(7)
    s0 = state(net, [veh(0, 0, plan=(P(1),), capacity=1)], [waiting(1, 1), waiting(2, 3)])
    # After picking 1 at node 1 (destination 2), the vehicle is at node 1 with 1 on board and no plan.
    s1 = state(net, [veh(0, 1, onboard=[1], capacity=1)], [waiting(2, 3)], [riding(1, 2, 0, rho=1.0)], t=1.0)
    pick = [Event(1.0, EventKind.PICKUP, vehicle=0, passenger=1)]
    literal = gh(net, retry_on=(EventKind.DROPOFF,))
    literal.decide(s0, alpha(0.0, 2))
    d = literal.decide(s1, pick)
    assert d is not None and d.kind == "insert-drop" and d.controls == {0: (D(1),)} and literal.queue == (2,)
    default = gh(net)
    default.decide(s0, alpha(0.0, 2))
    d = default.decide(s1, pick)
    assert d is not None and d.kind == "retry" and d.controls == {0: (D(1), P(2))} and default.queue == ()


def test_no_decision_without_work() -> None:
    """A drop-off with an empty queue and nothing picked up needs no decision."""
    net = line_graph(3)
    s = state(net, [veh(0, 1)], t=5.0)
    assert gh(net).decide(s, [Event(5.0, EventKind.DROPOFF, vehicle=0, passenger=3)]) is None


def test_bad_config_and_order_of_calls() -> None:
    """Requests cannot be retry events; decide before start is refused."""
    with pytest.raises(InputError, match="REQUEST"):
        GreedyInsertionConfig(retry_on=(EventKind.REQUEST,))
    with pytest.raises(InputError, match="not an event kind"):
        GreedyInsertionConfig(retry_on=(42,))  # type: ignore[arg-type]
    net = line_graph(3)
    with pytest.raises(InputError, match="before start"):
        GreedyInsertionPolicy().decide(state(net, [veh(0, 0)]), [])


# ------------------------------------------------------------------------------------- random states
def test_random_insertions_keep_old_plans_and_match_brute_force() -> None:
    """On random states GH changes one plan by inserting the pick only, at a position no dearer than any other."""
    net = grid_network(3, 3, 100.0)
    rng = np.random.default_rng(7)
    obj = Objective(omega=0.5, w_max=600.0, y_max=600.0)
    checked = 0
    for _ in range(40):
        s = random_state(rng, net)
        held = {st.passenger for v in s.vehicles.values() for st in v.plan if st.kind is StopKind.PICK}
        free = [i for i in s.waiting if i not in held]
        if not free:
            continue
        i = free[0]
        pol = gh(net, obj)
        d = pol.decide(s, alpha(10.0, i))
        assert d is not None
        # Brute force: every vehicle, every position, cost by full re-evaluation.
        best = (math.inf, -1, -1)
        for j, v in s.vehicles.items():
            for k in range(len(v.plan) + 1):
                plan = (*v.plan[:k], P(i), *v.plan[k:])
                t = stop_table(s, j, plan, obj)
                ev = evaluate(t, t.sequence(plan)[None])
                base = stop_table(s, j, v.plan, obj)
                if ev.feasible[0]:
                    delta = float(ev.cost[0]) - sequence_cost(base, base.sequence(v.plan))
                    if delta < best[0] - 1e-9:
                        best = (delta, j, k)
        if best[1] < 0:
            assert d.controls == {} and pol.queue == (i,)
            continue
        _, j, k = best
        old = s.vehicles[j].plan
        assert d.controls == {j: (*old[:k], P(i), *old[k:])}
        checked += 1
    assert checked >= 20


def test_cheapest_insertion_none_when_nothing_fits() -> None:
    """A C=1 vehicle with a pick planned has no feasible position for a second pick."""
    net = line_graph(4)
    s = state(net, [veh(0, 0, plan=(P(1),), capacity=1)], [waiting(1, 1), waiting(2, 2)])
    table = stop_table(s, 0, (P(1), P(2)), ORACLE)
    assert cheapest_insertion(table, [0], 1) is None


# ------------------------------------------------------------------------------------- simulator runs
class NeverRevised:
    """Wraps GH and checks, at every decision, that no pick already planned moves to another vehicle or goes."""

    node_arrival_epochs = False

    def __init__(self, inner: GreedyInsertionPolicy) -> None:
        self.inner = inner
        self.name = inner.name
        self.decisions = 0

    def start(self, setup: RunSetup) -> None:
        self.inner.start(setup)

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        d = self.inner.decide(state, events)
        if d is not None:
            self.decisions += 1
            for j, v in state.vehicles.items():
                new = d.controls.get(j, v.plan)
                kept = [s for s in new if s in v.plan]
                assert kept == list(v.plan), f"vehicle {j}: {v.plan} -> {new} reorders or drops stops"
        return d


@pytest.mark.parametrize("seed", range(6))
def test_simulated_runs_hold_invariants(seed: int) -> None:
    """Random small grids and fleets with the simulator's checks on: every request is delivered, none revised."""
    rng = np.random.default_rng(seed)
    net = grid_network(int(rng.integers(3, 5)), int(rng.integers(3, 5)), 100.0)
    n_veh = int(rng.integers(2, 5))
    fleet = Fleet(rng.integers(1, 5, n_veh), rng.uniform(5, 15, n_veh),
                  tuple(random_point(net, rng) for _ in range(n_veh)))
    req = random_requests(net, rng, 25, 600.0)
    pol = NeverRevised(GreedyInsertionPolicy())
    res = simulate(net, fleet, req, pol, Objective(omega=float(rng.choice([0.05, 0.5, 0.95]))),
                   stop=StopRule(end_time=20000.0), seed=seed, check=True,
                   dest_known_at_request=bool(seed % 2))
    ev = res.events
    assert (ev["event"] == "dropoff").sum() == len(req)
    assert pol.decisions > 0
    assert set(res.decisions["kind"]) <= {"insert-pick", "insert-drop", "retry"}
    assert (res.decisions["candidates"] > 0).all()


# ------------------------------------------------------------------------------------- gh-paper (own waiting)
def gh_paper(net: RoadNetwork) -> GreedyInsertionPolicy:
    from rsopt.baselines.gh import make_gh_paper

    pol = make_gh_paper()
    pol.start(RunSetup(net, Fleet([4, 4], [1.0, 1.0], (node_point(0), node_point(0))), ORACLE))
    return pol


def test_gh_paper_ignores_the_delay_to_passengers_on_board() -> None:
    """Vehicle 0 at node 5 carries 3 riders to node 10, vehicle 1 is empty at node 0, a request at node 3.

    ``gh``: vehicle 0 costs 0.05·2 + 3·0.05·4 = 0.70 at best (0.60 after its drops), vehicle 1 costs
    0.05·3 = 0.15, so vehicle 1. ``gh-paper`` counts only the new passenger's wait: 0.05·2 = 0.10 for
    vehicle 0 against 0.15, so vehicle 0 takes it first.
    """
    net = line_graph(11)
    board = [riding(i, 10, 0) for i in (1, 2, 3)]
    s = state(net, [veh(0, 5, onboard=[1, 2, 3], plan=(D(1), D(2), D(3))), veh(1, 0)], [waiting(4, 3)], board)
    plans = {0: (D(1), D(2), D(3)), 1: ()}
    sys_choice, _ = best_pick_insertion(s, plans, 4, ORACLE)
    own_choice, _ = best_pick_insertion(s, plans, 4, ORACLE, cost="own_wait")
    assert sys_choice is not None and own_choice is not None
    assert (sys_choice.vehicle, sys_choice.position, sys_choice.delta) == (1, 0, pytest.approx(0.15))
    assert (own_choice.vehicle, own_choice.position, own_choice.delta) == (0, 0, pytest.approx(0.10))
    assert gh(net).decide(s, alpha(0.0, 4)).controls == {1: (P(4),)}  # type: ignore[union-attr]
    d = gh_paper(net).decide(s, alpha(0.0, 4))
    assert d is not None and d.controls == {0: (P(4), D(1), D(2), D(3))}


def test_gh_paper_puts_a_pickup_before_an_earlier_one_it_delays() -> None:
    """Vehicle 0 at node 0 is going to pick 1 at node 2; a request at node 4, vehicle 1 at node 10.

    ``gh``: after pick 1 (0.05·(2+4) − 0.05·2 = 0.20) beats before it (0.05·(4+6) − 0.10 = 0.40) and
    vehicle 1 (0.05·6 = 0.30). ``gh-paper``: the new passenger waits 4 either way (0.20, a tie), so
    the earliest position wins and passenger 1's pickup is pushed back to t = 6.
    """
    net = line_graph(11)
    s = state(net, [veh(0, 0, plan=(P(1),)), veh(1, 10)], [waiting(1, 2), waiting(2, 4)])
    plans = {0: (P(1),), 1: ()}
    sys_choice, _ = best_pick_insertion(s, plans, 2, ORACLE)
    own_choice, _ = best_pick_insertion(s, plans, 2, ORACLE, cost="own_wait")
    assert sys_choice is not None and own_choice is not None
    assert (sys_choice.vehicle, sys_choice.plan, sys_choice.delta) == (0, (P(1), P(2)), pytest.approx(0.20))
    assert (own_choice.vehicle, own_choice.plan, own_choice.delta) == (0, (P(2), P(1)), pytest.approx(0.20))


def test_gh_paper_inserts_drops_like_gh() -> None:
    """At a pickup both variants insert the drop by the increase of everyone's cost (GH's rule at a pickup)."""
    net = line_graph(6)
    s = state(net, [veh(0, 2, onboard=[1, 2], plan=(D(1),))], [], [riding(1, 4, 0), riding(2, 0, 0, rho=1.0)], t=1.0)
    a = gh(net).decide(s, [Event(1.0, EventKind.PICKUP, vehicle=0, passenger=2)])
    b = gh_paper(net).decide(s, [Event(1.0, EventKind.PICKUP, vehicle=0, passenger=2)])
    assert a is not None and b is not None and a.controls == b.controls


def test_gh_cost_setting_is_validated_and_recorded() -> None:
    """``cost`` accepts only its two readings; ``gh`` records ``system``, ``gh-paper`` records ``own_wait``."""
    from rsopt.core.methods import make_policy

    with pytest.raises(InputError, match="cost"):
        GreedyInsertionConfig(cost="everyone")
    assert make_policy("gh").parameters["cost"] == "system"  # type: ignore[attr-defined]
    pol = make_policy("gh-paper")
    assert pol.name == "gh-paper" and pol.parameters["cost"] == "own_wait"  # type: ignore[attr-defined]
    assert make_policy("gh-paper", {"cost": "system"}).parameters["cost"] == "system"  # type: ignore[attr-defined]
