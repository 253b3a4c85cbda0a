"""Properties of the RHC builder on random small states (Lemma L1, horizon points, active sets, T-sets,
routes, p), checked against a literal re-implementation of docs/formulation.md's steps, and end-to-end
runs of the RHC methods in the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsopt.core.model import Fleet, Objective, Requests, StateView, Stop, StopKind
from rsopt.core.network import Point, RoadNetwork, grid_network
from rsopt.core.records import StopRule
from rsopt.core.tolerance import tolerance
from rsopt.engines.builtin import simulate
from rsopt.solvers.rhc import RHCParams, RHCPolicy
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.routes import responsibility
from tests.support.networks import quarter_point
from tests.support.rhc_states import case_setup, cases


# ---------------------------------------------------------------------------------------- the steps, literally
class Literal:
    """Steps 2b-3 written out directly on the StateView, one passenger and one point at a time."""

    def __init__(self, state: StateView, params: RHCParams, obj: Objective) -> None:
        self.s, self.p, self.o = state, params, obj
        self.net = state.network

    def prox(self, d: float) -> float:
        D = float(self.p.D_m)  # type: ignore[arg-type]
        return self.p.mu * max(0.0, D - d) / D

    def point(self, stop: Stop) -> Point:
        if stop.kind is StopKind.PICK:
            return self.s.waiting[stop.passenger].origin
        dest = self.s.onboard[stop.passenger].destination
        assert dest is not None
        return dest

    def v(self, stop: Stop, x: Point, t: float) -> float:
        mu = self.p.mu
        if stop.kind is StopKind.PICK:
            age = (1 - mu) * (t - self.s.waiting[stop.passenger].request_time) / self.o.w_max
        else:
            age = (1 - mu) * (t - self.s.onboard[stop.passenger].pickup_time) / self.o.y_max
        return age + self.prox(self.net.distance(x, self.point(stop)))

    def vbar(self, j: int, stop: Stop, x: Point, t: float, load: int, known: list[int], pool: list[int]) -> float:
        cap = self.s.vehicles[j].capacity
        c = self.point(stop)
        if stop.kind is StopKind.PICK:
            n, others, rhat = cap - load - 1, [m for m in pool if m != stop.passenger], known
        else:
            n, others, rhat = cap - load + 1, pool, [m for m in known if m != stop.passenger]
        near = sorted(others, key=lambda m: (self.net.distance(c, self.s.waiting[m].origin), m))[: max(n, 0)]
        vr = max((self.v(Stop.pick(m), c, t) for m in near), default=0.0)
        vh = max((self.v(Stop.drop(m), c, t) for m in rhat), default=0.0)
        return self.v(stop, x, t) + max(vr, vh)

    def raw_active(self, j: int, points: tuple[Point, ...], t: float) -> set[Stop]:
        veh = self.s.vehicles[j]
        cands = [Stop.drop(i) for i in veh.onboard] + [Stop.pick(i) for i in self.s.waiting]
        out: set[Stop] = set()
        for x in points:
            vals = [self.vbar(j, g, x, t, veh.load, list(veh.onboard), list(self.s.waiting)) for g in cands]
            best = max(vals)
            out |= {g for g, val in zip(cands, vals, strict=True) if val >= best - tolerance(best)}
        return out

    def future_sets(self) -> dict[int, set[Stop]]:
        """Ranks by the literal loop of eq. 23-24 (A22), then the capacity cascade."""
        vids = sorted(self.s.vehicles)
        rank_of: dict[int, dict[int, int]] = {}
        for m_id, pas in self.s.waiting.items():
            d = {q: self.net.distance(self.s.vehicles[q].position, pas.origin) for q in vids}
            B = sorted(vids, key=lambda q: (d[q], q))[: self.p.b]
            total = sum(d[q] for q in B)
            dbar = {q: (d[q] / total if total > 0 else 1 / len(B)) if q in B else 1.0 for q in vids}
            p = {q: float(responsibility(dbar[q], self.p.gamma)) for q in vids}
            left, m, ranks = list(vids), 1, {}
            while left:
                if len(left) == 1:
                    ranks[left[0]] = m
                    break
                if max(p[q] for q in left) == 0:
                    break
                top = min(left, key=lambda q: (-p[q], d[q], q))
                ranks[top] = m
                left.remove(top)
                m += 1
            rank_of[m_id] = ranks
        quota = {q: (0 if self.s.vehicles[q].leaving else self.s.vehicles[q].capacity - self.s.vehicles[q].load)
                 for q in vids}
        owner: dict[int, int] = {}
        for m in range(1, len(vids) + 1):
            for q in vids:
                mine = [i for i in self.s.waiting if i not in owner and rank_of[i].get(q) == m]
                mine.sort(key=lambda i: (self.net.distance(self.s.vehicles[q].position, self.s.waiting[i].origin), i))
                for i in mine:
                    if quota[q] > 0:
                        owner[i] = q
                        quota[q] -= 1
        return {q: {Stop.drop(i) for i in self.s.vehicles[q].onboard} | {Stop.pick(i) for i, o in owner.items()
                                                                         if o == q} for q in vids}

    def pair_value(self, j: int, g: Stop, future: set[Stop]) -> tuple[float, float, list[tuple[Stop, float, int]]]:
        """``(r, F, route)`` of pair (j, g) by the loop of eq. 25-27."""
        veh = self.s.vehicles[j]
        t0 = self.s.time
        tau = t0 + self.net.distance(veh.position, self.point(g)) / veh.speed
        r = self.reward(g, tau)
        load = veh.load + (1 if g.kind is StopKind.PICK else -1)
        known = [i for i in veh.onboard if g != Stop.drop(i)]
        pool = [i for i in self.s.waiting if g != Stop.pick(i)]
        rem = sorted(future - {g})
        pos, F, route = self.point(g), 0.0, []
        lam_len = self.p.discount_length(self.o)
        while True:
            elig = [h for h in rem if h.kind is StopKind.DROP or load < veh.capacity]
            if not elig:
                break
            vals = [self.vbar(j, h, pos, tau, load, known, pool) for h in elig]
            best = max(vals)
            theta = min(h for h, val in zip(elig, vals, strict=True) if val >= best - tolerance(best))
            tau += self.net.distance(pos, self.point(theta)) / veh.speed
            F += (1.0 if math.isinf(lam_len) else math.exp(-(tau - t0) / lam_len)) * self.reward(theta, tau)
            pos = self.point(theta)
            rem.remove(theta)
            if theta.kind is StopKind.PICK:
                load += 1
                pool.remove(theta.passenger)
            else:
                load -= 1
                known.remove(theta.passenger)
            route.append((theta, tau, load))
        return r, F, route

    def reward(self, g: Stop, tau: float) -> float:
        if g.kind is StopKind.PICK:
            return self.o.mu_w * (self.o.horizon_T - (tau - self.s.waiting[g.passenger].request_time))
        return self.o.mu_y * (self.o.horizon_T - (tau - self.s.onboard[g.passenger].pickup_time))

    def feasible(self, j: int) -> set[Stop]:
        veh = self.s.vehicles[j]
        out = {Stop.drop(i) for i in veh.onboard}
        if veh.load < veh.capacity and not veh.leaving:
            out |= {Stop.pick(i) for i in self.s.waiting}
        return out


# ---------------------------------------------------------------------------------------- the properties
@settings(max_examples=60, deadline=None)
@given(case=cases)
def test_horizon_lemma_points_and_active_sets(case: dict) -> None:
    """L1 (τ̂ ≥ t+H, equality for the minimiser); every horizon point at v_j·H; S_j ⊆ Φ_j, S_j ≠ ∅ ⇔
    Φ_j ≠ ∅, drops only in the carrier's S; S_raw equal to the literal argmax union of eq. 18."""
    state, params, obj = case_setup(case)
    sp, info = build_subproblem(state, params, obj)
    lit = Literal(state, params, obj)
    t, net = state.time, state.network
    times = [net.distance(v.position, lit.point(g)) / v.speed
             for j, v in state.vehicles.items() for g in lit.feasible(j)
             if net.distance(v.position, lit.point(g)) > 1e-9]
    assert info.H == pytest.approx(min(times, default=math.inf), rel=1e-12)
    ahead = sp.tau > t  # pairs at zero distance have τ̂ = t (A6)
    assert np.all(sp.tau[ahead] >= t + info.H - 1e-9)
    for j, v in state.vehicles.items():
        feas = lit.feasible(j)
        assert set(info.active[j]) <= feas
        assert bool(info.active[j]) == bool(feas)
        assert {g.passenger for g in info.active[j] if g.kind is StopKind.DROP} <= set(v.onboard)
        assert set(info.feasible(j)) == feas
        if j in info.horizon_points:
            for x in info.horizon_points[j]:
                assert net.distance(v.position, x) == pytest.approx(v.speed * info.H, rel=1e-9, abs=1e-9) \
                    or x == v.position
            assert set(info.raw_active[j]) == lit.raw_active(j, info.horizon_points[j], t + info.H)


@settings(max_examples=60, deadline=None)
@given(case=cases)
def test_future_sets_routes_and_coefficients(case: dict) -> None:
    """T-sets disjoint and within the free seats, route loads within 0..C_j, τ̂ non-decreasing along a
    route; T-sets, routes, r and F equal to the literal loops of steps 3-4."""
    state, params, obj = case_setup(case)
    sp, info = build_subproblem(state, params, obj)
    lit = Literal(state, params, obj)
    fut = {j: set(s) for j, s in info.future.items()}
    assert fut == lit.future_sets()
    picks = [g.passenger for s in info.future.values() for g in s if g.kind is StopKind.PICK]
    assert len(picks) == len(set(picks))
    for j, v in state.vehicles.items():
        assert sum(g.kind is StopKind.PICK for g in info.future[j]) <= v.capacity - v.load
        for g in info.active[j]:
            k = int(np.flatnonzero((sp.vehicles[sp.pair_vehicle] == j) & (sp.pair_kind == int(g.kind))
                                   & (sp.pair_passenger == g.passenger))[0])
            steps = info.routes[(j, g)]
            taus = [info.tau[(j, g)]] + [s.tau for s in steps]
            assert all(b >= a for a, b in zip(taus, taus[1:], strict=False))
            assert all(0 <= s.load <= v.capacity for s in steps)
            assert {s.stop for s in steps} <= fut[j] - {g}
            r, F, route = lit.pair_value(j, g, fut[j])
            assert [(s.stop, s.load) for s in steps] == [(h, load) for h, _, load in route]
            assert [s.tau for s in steps] == pytest.approx([tau for _, tau, _ in route])
            assert sp.r[k] == pytest.approx(r, rel=1e-12, abs=1e-12)
            assert sp.F[k] == pytest.approx(F, rel=1e-12, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(gamma=st.floats(0.0, 0.49), a=st.floats(-0.5, 2.0), h=st.floats(0.0, 0.1))
def test_responsibility_is_a_continuous_non_increasing_probability(gamma: float, a: float, h: float) -> None:
    """p ∈ [0, 1], p(a + h) ≤ p(a), and |p(a + h) − p(a)| ≤ h/(1 − 2Γ) (Lipschitz, hence continuous)."""
    pa, pb = float(responsibility(a, gamma)), float(responsibility(a + h, gamma))
    assert 0.0 <= pa <= 1.0 and 0.0 <= pb <= 1.0
    assert pb <= pa
    assert pa - pb <= h / (1 - 2 * gamma) + 1e-12
    assert float(responsibility(gamma, gamma)) == 1.0 and float(responsibility(1 - gamma, gamma)) == 0.0


# ---------------------------------------------------------------------------------------- end to end
def _poisson_requests(net: RoadNetwork, seed: int, n: int, rate_per_s: float) -> Requests:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.exponential(1.0 / rate_per_s, n))
    o, r = [], []
    while len(o) < n:
        a, b = quarter_point(net, rng), quarter_point(net, rng)
        if net.distance(a, b) >= 300.0:
            o.append(a)
            r.append(b)
    return Requests(t, tuple(o), tuple(r), source="poisson-test")


@pytest.mark.parametrize("solver", ["enum", "fast"])
def test_end_to_end_on_the_11x11_grid_keeps_every_invariant(solver: str) -> None:
    """RHC drives 4 vehicles through 30 Poisson requests on the 11x11 grid with the simulator's
    invariant checks on, delivers everyone, and repeats itself exactly with the same seed."""
    net = grid_network()
    req = _poisson_requests(net, 7, 30, 1 / 30)
    rng = np.random.default_rng(8)
    fleet = Fleet([4], [10.0], tuple(quarter_point(net, rng) for _ in range(4)))
    runs = []
    for _ in range(2):
        pol = RHCPolicy(RHCParams(lexmin=True), solver=solver)
        res = simulate(net, fleet, req, pol, Objective(), stop=StopRule(deliveries=30), check=True, seed=3)
        runs.append(res)
    res = runs[0]
    assert str(res.end_reason) == "30 measured deliveries"
    kinds = set(res.decisions["kind"])
    assert kinds == {"full", "threshold"}
    full = res.decisions[res.decisions["kind"] == "full"]
    assert (full["solver"] == solver).all() and (full["H_k"] > 0).all()
    cols = ["time", "event", "vehicle", "passenger", "node", "edge", "offset", "load"]
    assert runs[0].events[cols].equals(runs[1].events[cols])
    # An α-only epoch changes at most one control per new passenger.
    thr = res.decisions[res.decisions["kind"] == "threshold"]
    assert (thr["switches"] <= thr["new_passengers"]).all()
