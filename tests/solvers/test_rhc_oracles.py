"""The RHC controller on hand-checked scenarios: hand-worked oracles O1-O10 and more, step by step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rsopt.core.errors import InputError
from rsopt.core.methods import make_policy
from rsopt.core.metrics import passenger_table
from rsopt.core.model import (
    Event,
    EventKind,
    Fleet,
    Objective,
    Requests,
    RunSetup,
    StateView,
    Stop,
    VehicleView,
)
from rsopt.core.network import Point, RoadNetwork, node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.rhc import RHCParams, RHCPolicy
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import make_context
from rsopt.solvers.rhc.horizon import horizon_points, planning_horizon
from rsopt.solvers.rhc.policy import wake_time
from rsopt.solvers.rhc.routes import future_sets, priority_ranks, responsibility
from rsopt.solvers.rhc.threshold import threshold_rule
from rsopt.solvers.rhc.values import total_travel_value
from rsopt.solvers.subproblem import RewardMode, SubproblemTooLarge
from tests.support.rhc_oracles import OBJ, PAR, BruteForce, D, P, line, pair, riding, ring, solve, state, veh, waiting


# ---------------------------------------------------------------------------------------- the oracles O1-O10
@pytest.mark.parametrize("mode", [RewardMode.R2, RewardMode.R1])
def test_o1_one_vehicle_one_passenger(mode: RewardMode) -> None:
    """O1: H = 3, S = {pick a}, r = 0.05·97 = 4.85, F = 0, value 4.85 in both reward modes."""
    st = state(line(6), [veh(0, 0)], [waiting(0, 3)])
    sp, info = build_subproblem(st, PAR.replace(reward_mode=mode), OBJ)
    assert info.H == pytest.approx(3.0)
    assert info.active == {0: (P(0),)}
    k = pair(sp, 0, P(0))
    assert sp.r[k] == pytest.approx(4.85) and sp.F[k] == pytest.approx(0.0) and sp.tau[k] == pytest.approx(3.0)
    value, stops = solve(sp)
    assert value == pytest.approx(4.85) and stops == [P(0)]


def test_o3_two_vehicles_one_passenger_is_exclusive() -> None:
    """O3: both vehicles list pick a; the exclusive optimum is (a, IDLE) = 4.90, (IDLE, a) = 4.80."""
    st = state(line(7), [veh(0, 0), veh(1, 6)], [waiting(0, 2)])
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.H == pytest.approx(2.0)
    assert info.active == {0: (P(0),), 1: (P(0),)}
    assert info.ranks == {0: (0, 1)}  # d̄ = 1/3, 2/3: p = 0.78, 0.22
    value, stops = solve(sp)
    assert value == pytest.approx(4.90) and stops == [P(0), None]
    assert sp.value(np.array([-1, pair(sp, 1, P(0))])) == pytest.approx(4.80)
    both = np.array([pair(sp, 0, P(0)), pair(sp, 1, P(0))])
    assert float(np.sum(sp.r[both] + sp.F[both])) == pytest.approx(9.70)  # what R2 would count without A20
    with pytest.raises(ValueError):
        sp.value(both)


def test_o4_full_vehicle_keeps_only_the_nearer_drop() -> None:
    """O4: H = 2 (the pickup at distance 1 is ignored), S_raw = {pick 3, drop 1}, S = {drop 1}, 9.55."""
    st = state(line(7), [veh(0, 3, onboard=(1, 2), cap=2)], [waiting(3, 4)], [riding(1, 5, 0), riding(2, 0, 0)])
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.H == pytest.approx(2.0)
    assert set(info.horizon_points[0]) == {node_point(1), node_point(5)}
    assert info.raw_active[0] == (D(1), P(3))
    assert info.active[0] == (D(1),)
    k = pair(sp, 0, D(1))
    assert sp.r[k] == pytest.approx(4.90) and sp.F[k] == pytest.approx(4.65)
    (step,) = info.routes[(0, D(1))]
    assert step.stop == D(2) and step.tau == pytest.approx(7.0) and step.load == 0
    assert solve(sp)[0] == pytest.approx(9.55)


@pytest.mark.parametrize(("a_at", "vbar_a", "vbar_i", "switch"), [(8, 0.25, 0.60, True), (4, 0.65, 0.80, False)])
def test_o5_threshold_rule(a_at: int, vbar_a: float, vbar_i: float, switch: bool) -> None:
    """O5: Δ = V̄_i − V̄_A is 0.35 > Θ (switch) with A at 8, and 0.15 (keep) with A at 4."""
    st = state(line(11), [veh(0, 0, plan=(P(0),))], [waiting(0, a_at), waiting(1, 1)])
    ctx = make_context(st, PAR, OBJ)
    assert total_travel_value(ctx, 0, P(0), node_point(0), 0.0) == pytest.approx(vbar_a)
    assert total_travel_value(ctx, 0, P(1), node_point(0), 0.0) == pytest.approx(vbar_i)
    steps, changed = threshold_rule(ctx, [1], PAR.theta)
    assert steps[0].delta == pytest.approx(vbar_i - vbar_a)
    assert steps[0].switched is switch
    assert changed == ({0: P(1)} if switch else {})
    # The policy answers a batch of requests only with the threshold rule.
    pol = RHCPolicy(PAR, solver=BruteForce())
    pol.start(RunSetup(st.network, None, OBJ))  # type: ignore[arg-type]
    first = pol.decide(st, [Event(0.0, EventKind.WAKE)])  # a full solve: κ pending at t + H = 1
    assert first is not None and first.kind == "full" and first.wake_at == pytest.approx(1.0)
    dec = pol.decide(st, [Event(0.0, EventKind.REQUEST, passenger=1)])
    assert dec is not None and dec.kind == "threshold" and dec.wake_at is None
    assert dict(dec.controls) == ({0: (P(1),)} if switch else {})
    assert dec.stats["switches"] == int(switch) and dec.stats["delta_max"] == pytest.approx(vbar_i - vbar_a)


def test_far_request_to_an_idle_fleet_is_served() -> None:
    """An idle fleet (H = ∞, no κ pending) and a request too far for the threshold rule (Δ = 0.05 < Θ):
    the request opens a full solve at once, which sends the vehicle; later requests use the rule."""
    net = line(12)
    req = Requests(np.array([1.0, 2.5]), (node_point(9), node_point(5)), (node_point(11), node_point(7)))
    fleet = Fleet([4], [1.0], (node_point(0),))
    res = simulate(net, fleet, req, RHCPolicy(PAR, solver=BruteForce()), OBJ, stop=StopRule(deliveries=2),
                   check=True)
    assert str(res.end_reason) == "2 measured deliveries"
    at1 = res.decisions[res.decisions["time"] == 1.0].iloc[0]
    assert at1["kind"] == "full" and at1["trigger"] == "request-idle"
    assert res.decisions[res.decisions["time"] == 2.5].iloc[0]["kind"] == "threshold"
    first = passenger_table(res).iloc[0]
    assert first["pickup_s"] == pytest.approx(10.0)  # left at t = 1, 9 m at 1 m/s


@pytest.mark.parametrize(("omega", "pick_value", "drop_value", "choice"),
                         [(0.95, 9.78, 9.42, P(2)), (0.05, 9.42, 9.78, D(1)), (0.5, 9.60, 9.60, D(1))],
                         ids=["0.95-picks", "0.05-drops", "0.5-tie-drops"])
def test_o6_omega_decides_between_drop_and_pick(omega: float, pick_value: float, drop_value: float,
                                                 choice: Stop) -> None:
    """O6: S = {drop 1, pick 2}; ω = 0.95 picks, ω = 0.05 drops, ω = 0.5 ties and the key rule drops."""
    obj = Objective(omega=omega, w_max=10.0, y_max=10.0, horizon_T=100.0)
    st = state(line(5), [veh(0, 2, onboard=(1,))], [waiting(2, 0)], [riding(1, 4, 0)])
    sp, info = build_subproblem(st, PAR, obj)
    assert info.active[0] == (D(1), P(2))
    kp, kd = pair(sp, 0, P(2)), pair(sp, 0, D(1))
    assert sp.r[kp] + sp.F[kp] == pytest.approx(pick_value)
    assert sp.r[kd] + sp.F[kd] == pytest.approx(drop_value)
    assert solve(sp)[1] == [choice]


def _o8_network() -> RoadNetwork:
    # Node 2 is a dead end, so the graph is not strongly connected: built directly, not by build_network.
    return RoadNetwork("o8", ("0", "1", "2", "3"), np.zeros((4, 2)), ("a", "b", "c", "d"),
                       np.array([0, 1, 1, 3]), np.array([1, 2, 3, 0]), np.array([3.0, 2.0, 4.0, 1.0]),
                       np.full(4, np.inf))


@pytest.mark.parametrize(("radius", "expected"), [
    (1.0, {Point(-1, 0, 2.0)}),
    (4.0, {node_point(2), Point(-1, 2, 2.0)}),
    (6.0, {node_point(2), node_point(3)}),
    (6.5, {node_point(2), Point(-1, 3, 0.5)}),
], ids=["R=1", "R=4", "R=6", "R=6.5"])
def test_o8_horizon_points_on_a_directed_graph(radius: float, expected: set[Point]) -> None:
    """O8: horizon points from x = (0→1, 1) with a dead end at node 2 and a one-way loop back."""
    net = _o8_network()
    pts = horizon_points(net, Point(-1, 0, 1.0), radius)
    assert set(pts) == expected and len(pts) == len(expected)


def test_o8_point_distances() -> None:
    """O8: d(x, (0→1, 2.5)) = 1.5, the reverse 6.5, and nothing comes back from the dead end."""
    net = _o8_network()
    x, y = Point(-1, 0, 1.0), Point(-1, 0, 2.5)
    assert net.distance(x, y) == pytest.approx(1.5)
    assert net.distance(y, x) == pytest.approx(6.5)
    assert math.isinf(net.distance(node_point(2), x))


def test_horizon_point_ahead_on_own_edge_is_not_on_the_frontier() -> None:
    """Past the whole loop (R = 8.5) the way round reaches (0→1, 1.5), but that point is 0.5 ahead."""
    assert horizon_points(_o8_network(), Point(-1, 0, 1.0), 8.5) == (node_point(2),)


@pytest.mark.parametrize(("dbar", "p"), [(0.1, 1.0), (0.2, 1.0), (0.35, 0.75), (0.5, 0.5), (0.8, 0.0), (0.9, 0.0)])
def test_o10_relative_responsibility(dbar: float, p: float) -> None:
    """O10: p with Γ = 0.2 at hand-checked sample points."""
    assert float(responsibility(dbar, 0.2)) == pytest.approx(p)


# ---------------------------------------------------------------------------------------- our own scenarios
def test_one_way_ring_distances_and_values() -> None:
    """One-way ring 0→1→2→3→0: o_a = 3 is three ahead; H = 1 from b, S = {pick b}, F picks a at τ = 3."""
    st = state(ring(4), [veh(0, 0)], [waiting(0, 3), waiting(1, 1)])
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.H == pytest.approx(1.0)
    assert info.horizon_points[0] == (node_point(1),)
    ctx = info.context
    # At node 1 and t = 1: V̄_b = 0.55 + V_a(o_b) = 0.55 + 0.45; V̄_a = 0.45 + V_b(o_a) = 0.45 + 0.45.
    assert total_travel_value(ctx, 0, P(1), node_point(1), 1.0) == pytest.approx(1.00)
    assert total_travel_value(ctx, 0, P(0), node_point(1), 1.0) == pytest.approx(0.90)
    assert info.active[0] == (P(1),)
    assert info.future[0] == (P(0), P(1))  # a lone vehicle takes every passenger (the vacuous rank)
    k = pair(sp, 0, P(1))
    assert sp.r[k] == pytest.approx(0.05 * 99) and sp.F[k] == pytest.approx(0.05 * 97)
    assert [s.tau for s in info.routes[(0, P(1))]] == pytest.approx([3.0])


def test_mid_edge_start_and_a_tie_broken_by_key() -> None:
    """Vehicle at (1→2, 0.5): a at node 1 is 1.5 away the long way round, as is b at node 3; both
    are active, both pairs are worth 4.925 + 4.825, and the lexicographic rule picks a."""
    net = line(5)
    x = net.edge_point(net.edge_index("1>2"), 0.5)
    st = state(net, [veh(0, x)], [waiting(0, 1), waiting(1, 3)])
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.H == pytest.approx(1.5)
    assert set(info.horizon_points[0]) == {node_point(1), node_point(3)}
    assert info.active[0] == (P(0), P(1))
    for i in (0, 1):
        k = pair(sp, 0, P(i))
        assert sp.r[k] == pytest.approx(0.05 * 98.5) and sp.F[k] == pytest.approx(0.05 * 96.5)
    assert solve(sp)[1] == [P(0)]


def test_target_ahead_on_the_same_edge() -> None:
    """A pickup ahead on the vehicle's own edge is at the offset difference, and sets H."""
    net = line(4)
    e = net.edge_index("1>2")
    st = state(net, [veh(0, net.edge_point(e, 0.2))], [waiting(0, net.edge_point(e, 0.7)), waiting(1, 0)])
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.H == pytest.approx(0.5)
    assert info.horizon_points[0] == (net.edge_point(e, 0.7),)
    # At the horizon point, t = 0.5: V̄_0 = 0.525 + V_1(o_0) = 0.525 + 0.41; V̄_1 = 0.41 + 0.44.
    assert total_travel_value(info.context, 0, P(0), net.edge_point(e, 0.7), 0.5) == pytest.approx(0.935)
    assert total_travel_value(info.context, 0, P(1), net.edge_point(e, 0.7), 0.5) == pytest.approx(0.85)
    assert info.active[0] == (P(0),)
    assert sp.tau[pair(sp, 0, P(0))] == pytest.approx(0.5)


def test_full_vehicle_is_skipped_by_the_threshold_rule() -> None:
    """A full vehicle cannot take a new passenger even when it is the nearest; the empty one does."""
    st = state(line(8), [veh(0, 0, onboard=(5,), cap=1), veh(1, 7)], [waiting(9, 1)], [riding(5, 6, 0)])
    steps, changed = threshold_rule(make_context(st, PAR, OBJ), [9], PAR.theta)
    assert set(steps[0].deltas) == {1}
    assert steps[0].vehicle == 1


def test_threshold_ties_go_to_the_lowest_id_and_batches_run_in_id_order() -> None:
    """Two equidistant idle vehicles tie for the first request: vehicle 0 gets it; the second
    request, processed next, sees vehicle 0 busy and goes to vehicle 1."""
    st = state(line(9), [veh(0, 2), veh(1, 6)], [waiting(3, 4), waiting(4, 4)])
    steps, changed = threshold_rule(make_context(st, PAR, OBJ), [4, 3], PAR.theta)
    assert [s.passenger for s in steps] == [3, 4]
    assert steps[0].deltas[0] == pytest.approx(steps[0].deltas[1])
    assert changed == {0: P(3), 1: P(4)}


def test_ranks_tie_by_id_and_the_capacity_cascade_passes_to_rank_two() -> None:
    """A passenger nearest to a full vehicle goes to its second-ranked vehicle (the paper's j1→j2);
    equidistant vehicles rank by id."""
    st = state(line(7), [veh(0, 2, onboard=(7,), cap=1), veh(1, 6)], [waiting(0, 3)], [riding(7, 0, 0)])
    ctx = make_context(st, PAR, OBJ)
    ranks, p = priority_ranks(ctx, 2, 0.2)
    assert list(ranks[0]) == [0, 1, -1]  # d̄ = 1/4, 3/4
    assert p[0, :2] == pytest.approx([(0.8 - 0.25) / 0.6, (0.8 - 0.75) / 0.6])
    fut = future_sets(ctx, ranks)
    assert [ctx.stop(g) for g in fut[0]] == [D(7)] and [ctx.stop(g) for g in fut[1]] == [P(0)]
    tie = state(line(7), [veh(0, 1), veh(1, 5)], [waiting(0, 3)])
    ranks, p = priority_ranks(make_context(tie, PAR, OBJ), 2, 0.2)
    assert list(ranks[0][:2]) == [0, 1] and p[0, 0] == p[0, 1] == pytest.approx(0.5)


def test_zero_distance_target_joins_s_and_infinite_horizon_idles() -> None:
    """A vehicle standing at a pickup has it in S at τ̂ = t (A6); with no target at positive
    distance H = ∞, and the policy asks for no wake-up."""
    st = state(line(4), [veh(0, 1)], [waiting(0, 1)], t=5.0)
    sp, info = build_subproblem(st, PAR, OBJ)
    assert math.isinf(info.H)
    assert info.active[0] == (P(0),)
    assert sp.tau[0] == pytest.approx(5.0) and sp.r[0] == pytest.approx(0.05 * (100 - 5))  # waited 5 s
    pol = RHCPolicy(PAR, solver=BruteForce())
    pol.start(RunSetup(st.network, None, OBJ))  # type: ignore[arg-type]
    dec = pol.decide(st, [Event(5.0, EventKind.WAKE)])
    assert dec is not None and dec.kind == "full"
    assert dict(dec.controls) == {0: (P(0),)} and dec.wake_at == math.inf
    empty = state(line(4), [veh(0, 1, plan=(P(3),))], [], t=5.0)  # a stale plan is cleared to IDLE
    dec = pol.decide(empty, [Event(5.0, EventKind.WAKE)])
    assert dec is not None and dict(dec.controls) == {0: ()} and dec.wake_at == math.inf


def test_full_solve_sends_only_changed_plans_and_wakes_at_the_horizon() -> None:
    """O3 through the policy: vehicle 0 already heading to a keeps its plan (no control), vehicle 1
    heading to a as well is told to idle; wake-up at t + H and the size and timing stats."""
    st = state(line(7), [veh(0, 0, plan=(P(0),)), veh(1, 6, plan=())], [waiting(0, 2)], t=10.0)
    pol = RHCPolicy(PAR, solver=BruteForce())
    pol.start(RunSetup(st.network, None, OBJ))  # type: ignore[arg-type]
    dec = pol.decide(st, [Event(10.0, EventKind.NODE, vehicle=1, node=6)])
    assert dec is not None and dec.kind == "full"
    assert dict(dec.controls) == {}
    assert dec.wake_at == pytest.approx(12.0)
    s = dec.stats
    assert (s["sp_vehicles"], s["sp_pairs"], s["sp_options"], s["sp_joint_choices"]) == (2, 2, 4, 4)
    assert s["H_k"] == pytest.approx(2.0) and s["solver"] == "brute"
    assert s["objective"] == pytest.approx(0.05 * (100 - 12))  # φ = 0, picked at τ̂ = 12
    assert s["build_s"] >= 0 and s["solve_s"] >= 0


def test_leaving_vehicle_takes_no_pickups() -> None:
    """A vehicle that is leaving keeps only its drops in Φ, S and T."""
    st = state(line(6), [veh(0, 2, onboard=(4,), leaving=True), veh(1, 5)], [waiting(0, 3)], [riding(4, 0, 0)])
    sp, info = build_subproblem(st, PAR, OBJ)
    assert info.feasible(0) == (D(4),)
    assert info.active[0] == (D(4),) and info.future[0] == (D(4),)
    assert info.future[1] == (P(0),)


def test_sticky_target_keeps_the_current_target() -> None:
    """With sticky_target, a vehicle's current (feasible) target stays in S even when not an argmax."""
    st = state(line(11), [veh(0, 0, plan=(P(0),))], [waiting(0, 9), waiting(1, 2)])
    _, plain = build_subproblem(st, PAR, OBJ)
    _, sticky = build_subproblem(st, PAR.replace(sticky_target=True), OBJ)
    assert plain.active[0] == (P(1),)
    assert sticky.active[0] == (P(0), P(1))


def test_discount_scales_future_rewards_only() -> None:
    """With λ = exp(−Δ/Λ), Λ = T, the future reward of O4 is discounted and r is not."""
    st = state(line(7), [veh(0, 3, onboard=(1, 2), cap=2)], [waiting(3, 4)], [riding(1, 5, 0), riding(2, 0, 0)])
    sp, _ = build_subproblem(st, PAR.replace(discount="exp"), OBJ)
    assert sp.r[0] == pytest.approx(4.90)
    assert sp.F[0] == pytest.approx(4.65 * math.exp(-7.0 / 100.0))


def test_wake_time_is_on_the_grid_and_after_now() -> None:
    """t + H is rounded to 1e-6 s, and a horizon under the grid still wakes strictly later."""
    assert wake_time(10.0, 2.0000004) == pytest.approx(12.0)
    assert wake_time(10.0, 1e-9) > 10.0
    assert wake_time(3.0, math.inf) == math.inf


def test_planning_horizon_ignores_pickups_of_full_vehicles_and_uses_speed() -> None:
    """H is a time: distance over the vehicle's speed; a full vehicle's pickups do not count."""
    st = state(line(9), [VehicleView(0, node_point(0), 0, 4, 2.0, (), ()),
                         veh(1, 4, onboard=(6,), cap=1)], [waiting(0, 5)], [riding(6, 8, 1)])
    assert planning_horizon(make_context(st, PAR, OBJ)) == pytest.approx(2.5)  # 5 m at 2 m/s < 4 m at 1 m/s


# ---------------------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(("field", "value"), [
    ("mu", 1.5), ("D_m", 0.0), ("D_m", math.inf), ("theta", -0.1), ("gamma", 0.5), ("b", 1), ("b", 2.5),
    ("discount", "geometric"), ("discount_scale", -1.0), ("reward_mode", "r3"), ("replan_on_zeta", 1),
    ("enum_limit", 0), ("lexmin", "yes"),
])
def test_invalid_parameters_are_input_errors_naming_the_parameter(field: str, value: object) -> None:
    """Each bad parameter value is refused with an InputError that names it."""
    with pytest.raises(InputError, match=field):
        RHCParams(**{field: value})  # type: ignore[arg-type]


def test_parameter_defaults_follow_the_literal_readings() -> None:
    """Defaults: μ = 0.5, D = 3000 m, Θ = 0.3, Γ = 0.2, b = 3, λ = exp with Λ = T, R2, ζ epochs."""
    p = RHCParams()
    assert (p.mu, p.D_m, p.theta, p.gamma, p.b) == (0.5, 3000.0, 0.3, 0.2, 3)
    assert p.mode is RewardMode.R2 and p.replan_on_zeta and not p.sticky_target and not p.lexmin
    assert p.discount_length(Objective()) == Objective().horizon_T
    assert math.isinf(p.replace(discount="none").discount_length(Objective()))
    assert RHCParams(reward_mode="r1").mode is RewardMode.R1
    assert RHCParams(D_m=None).distance_scale(line(4)) == pytest.approx(3.0)


def test_enumeration_limit_is_passed_to_the_solver() -> None:
    """rhc-enum refuses a subproblem over its enumeration limit with a clear error."""
    st = state(line(7), [veh(0, 0), veh(1, 6)], [waiting(0, 2)])
    pol = RHCPolicy(PAR.replace(enum_limit=3), solver="enum")
    pol.start(RunSetup(st.network, None, OBJ))  # type: ignore[arg-type]
    with pytest.raises(SubproblemTooLarge, match="limit"):
        pol.decide(st, [Event(0.0, EventKind.WAKE)])


# ---------------------------------------------------------------------------------------- registered solvers
def _oracle_states() -> list[tuple[str, StateView, Objective, float, list[Stop | None]]]:
    o6 = state(line(5), [veh(0, 2, onboard=(1,))], [waiting(2, 0)], [riding(1, 4, 0)])
    return [
        ("O1", state(line(6), [veh(0, 0)], [waiting(0, 3)]), OBJ, 4.85, [P(0)]),
        ("O3", state(line(7), [veh(0, 0), veh(1, 6)], [waiting(0, 2)]), OBJ, 4.90, [P(0), None]),
        ("O4", state(line(7), [veh(0, 3, onboard=(1, 2), cap=2)], [waiting(3, 4)],
                     [riding(1, 5, 0), riding(2, 0, 0)]), OBJ, 9.55, [D(1)]),
        ("O6 ω=.95", o6, Objective(0.95, 10.0, 10.0, 100.0), 9.78, [P(2)]),
        ("O6 ω=.05", o6, Objective(0.05, 10.0, 10.0, 100.0), 9.78, [D(1)]),
        ("O6 ω=.5", o6, OBJ, 9.60, [D(1)]),
    ]


@pytest.mark.parametrize("name", sorted(load_solvers()))
def test_registered_solvers_reproduce_the_oracle_decisions(name: str) -> None:
    """Every registered solver finds the oracle value and, with lexmin, the oracle decision (R2)."""
    solver = load_solvers()[name]()
    for label, st, obj, value, decision in _oracle_states():
        sp, _ = build_subproblem(st, PAR, obj)
        sol = solver.solve(sp, lexmin=True)
        got = [None if c < 0 else (D if sp.pair_kind[c] == 0 else P)(int(sp.pair_passenger[c])) for c in sol.choice]
        assert sol.value == pytest.approx(value), label
        assert got == decision, label


@pytest.mark.parametrize(
    ("method", "solver"),
    [("rhc-enum", "enum"), ("rhc-milp", "milp"), ("rhc", "fast"),
     ("rhc-paper-enum", "enum"), ("rhc-paper-milp", "milp"), ("rhc-paper", "fast")],
)
def test_methods_are_registered_entry_points(method: str, solver: str) -> None:
    """`rsopt run --method rhc[-paper][-enum|-milp]` builds the RHC policy with its preset and solver."""
    from rsopt.solvers.rhc import CHOSEN, PAPER

    pol = make_policy(method)
    assert isinstance(pol, RHCPolicy) and pol.name == method and pol.node_arrival_epochs
    assert pol.params == (PAPER if method.startswith("rhc-paper") else CHOSEN)
    st = state(line(7), [veh(0, 0), veh(1, 6)], [waiting(0, 2)])
    pol.start(RunSetup(st.network, None, OBJ))  # type: ignore[arg-type]
    dec = pol.decide(st, [Event(0.0, EventKind.WAKE)])
    assert dec is not None and dec.stats["solver"] == solver and dict(dec.controls) == {0: (P(0),)}


def test_presets() -> None:
    """`rhc-paper` is `RHCParams()` exactly, `rhc` the chosen readings; overrides apply on top of the preset."""
    from rsopt.solvers.rhc import CHOSEN, PAPER, preset

    assert PAPER == RHCParams() and preset("rhc-paper") is PAPER and preset("rhc") is CHOSEN
    assert CHOSEN != PAPER
    pol = make_policy("rhc", {"mu": "0.25"})
    assert isinstance(pol, RHCPolicy) and pol.params == CHOSEN.replace(mu=0.25)
    assert pol.parameters["sticky_target"] is CHOSEN.sticky_target
    pol = make_policy("rhc-paper-milp", {"sticky_target": "true"})
    assert isinstance(pol, RHCPolicy) and pol.params == PAPER.replace(sticky_target=True)
    with pytest.raises(InputError, match="preset"):
        preset("rhc-best")
