"""Simulated time always advances under RHC (docs/formulation.md, "Departures", 8).

The recorded livelock: a vehicle left IDLE millimetres from a target (the passenger it holds in
its future set, which another vehicle drives over to take) makes ``H_k`` that tiny distance over
its speed, and every wake-up at ``t_k + H_k`` re-solves to the same decision. The controller now
wakes at the horizon of the vehicles that move, so an idle vehicle's distances cannot set it.
These tests make the decisions adversarial (a solver that never lets the near vehicle move), since
progress must hold whatever the subproblem's optimum is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rsopt.core.errors import RunStopped
from rsopt.core.model import Event, EventKind, Fleet, Objective, Requests, RunSetup
from rsopt.core.network import Point, grid_network, node_point
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from rsopt.solvers.assignment import AssignmentSolver
from rsopt.solvers.rhc import CHOSEN, PAPER, RHCPolicy
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.horizon import wake_horizon
from rsopt.solvers.subproblem import RewardMode, Solution, Subproblem
from tests.support.rhc_oracles import OBJ, PAR, P, line, riding, state, veh, waiting


class KeepIdle:
    """The exact optimum with some vehicles forced IDLE: the adversary of the livelock."""

    name = "keep-idle"

    def __init__(self, idle: set[int]) -> None:
        self.idle = idle
        self.inner = AssignmentSolver()

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        forced = np.isin(problem.vehicles, sorted(self.idle))
        keep = ~forced[problem.pair_vehicle]
        index = np.flatnonzero(keep)
        sub = Subproblem(
            vehicles=problem.vehicles, pair_vehicle=problem.pair_vehicle[keep], pair_kind=problem.pair_kind[keep],
            pair_passenger=problem.pair_passenger[keep], r=problem.r[keep], F=problem.F[keep],
            tau=problem.tau[keep], reward_mode=problem.reward_mode,
            idle=(problem.options > problem.pair_count) | forced,  # the adversary overrides loaded_never_idle
        )
        sol = self.inner.solve(sub, lexmin=lexmin)
        choice = np.full(problem.n_vehicles, -1, dtype=np.int64)
        choice[sol.choice >= 0] = index[sol.choice[sol.choice >= 0]]
        return Solution(choice, sol.value)  # the adversary may idle a vehicle the problem would not


def batch_limit(n: int):
    """A run monitor that stops a run after ``n`` batches, so that a livelock fails fast instead of hanging."""
    seen = [0]

    def monitor(t: float, delivered: int) -> None:
        seen[0] += 1
        if seen[0] > n:
            raise RunStopped(f"{n} batches by t = {t:.9g} s")

    return monitor


def _near(net_len: int, gap: float) -> tuple[object, Point]:
    net = line(net_len)
    return net, net.edge_point(net.edge_index("2>3"), 1.0 - gap)


@pytest.mark.parametrize("gap", [5.9e-3, 1e-7])
def test_idle_vehicle_millimetres_from_the_passenger_does_not_set_the_wake_up(gap: float) -> None:
    """The recorded state: vehicle 0 (3 on board) stands ``gap`` m from passenger 10, vehicle 1 drives 17 m to it.

    ``H_k`` is ``gap`` (the idle vehicle's distance), but the wake-up is at the horizon of vehicle 1, the
    one that moves: 1 s, its distance to passenger 11 at node 19, not ``t + gap``.
    """
    net, x = _near(31, gap)
    st = state(net, [veh(0, x, onboard=(1, 2, 3)), veh(1, 20)], [waiting(10, 3), waiting(11, 19)],
               [riding(1, 30, 0), riding(2, 30, 0), riding(3, 30, 0)])
    pol = RHCPolicy(PAR, solver=KeepIdle({0}))
    pol.start(RunSetup(net, None, OBJ))  # type: ignore[arg-type]
    dec = pol.decide(st, [Event(0.0, EventKind.WAKE)])
    assert dec is not None
    assert dec.stats["H_k"] == pytest.approx(gap, rel=1e-6)
    assert 0 not in dec.controls and dict(dec.controls)[1] == (P(11),)  # vehicle 0 stays idle
    assert dec.wake_at == pytest.approx(1.0)  # vehicle 1, at node 20, is 1 m from passenger 11
    sp, info = build_subproblem(st, PAR, OBJ)
    assert wake_horizon(info.context, np.array([True, True])) == pytest.approx(info.H)
    assert wake_horizon(info.context, np.array([False, False])) == math.inf


@pytest.mark.parametrize("gap", [5.9e-3, 1e-7])
@pytest.mark.parametrize("replan_on_zeta", [True, False])
def test_run_with_a_vehicle_idling_next_to_a_passenger_finishes(gap: float, replan_on_zeta: bool) -> None:
    """Vehicle 0 starts ``gap`` m before passenger 0's origin and is never allowed to move; vehicle 1
    drives 17 m to take it. Before the fix this took 17/gap wake-ups (2,900, or 1.7e7 on the 1e-6 s
    grid); now the run ends with a few dozen full solves."""
    net, x = _near(21, gap)
    fleet = Fleet(np.array([4, 4]), np.array([1.0, 1.0]), (x, node_point(20)))
    req = Requests(np.array([0.0]), (node_point(3),), (node_point(10),))
    pol = RHCPolicy(PAR.replace(replan_on_zeta=replan_on_zeta), solver=KeepIdle({0}))
    res = simulate(net, fleet, req, pol, OBJ, stop=StopRule(deliveries=1), check=True, monitor=batch_limit(500))
    assert str(res.end_reason) == "1 measured deliveries"
    full = res.decisions[res.decisions["kind"] == "full"]
    assert len(full) <= 40
    assert res.end_time == pytest.approx(17.0 + 7.0)  # pickup at 17, drop-off 7 m further


# ------------------------------------------------------------------------------- property: random runs
PRESETS = {
    "rhc-paper": PAPER,
    "rhc": CHOSEN,
    "rhc+new-readings": CHOSEN.replace(ride_charge=1.0, loaded_never_idle=True),
}


def _random_run(seed: int, preset: str, mode: RewardMode, replan: bool, *, adversary: bool):
    rng = np.random.default_rng(seed)
    net = grid_network(3, 3, 150.0, name="g3")
    n_veh, n_req = int(rng.integers(2, 4)), int(rng.integers(4, 9))
    pts = [node_point(int(n)) for n in rng.integers(0, net.n_nodes, n_veh)]
    # Some vehicles start a hair away from a junction, the shape of the recorded livelock.
    start = tuple(
        net.edge_point(int(e), float(net.edge_length[e]) - 10.0 ** -float(rng.integers(3, 8)))
        if rng.random() < 0.5 else p
        for e, p in zip(rng.integers(0, net.n_edges, n_veh), pts, strict=True)
    )
    fleet = Fleet(rng.integers(1, 5, n_veh), rng.uniform(5.0, 12.0, n_veh), start)
    times = np.round(np.sort(rng.uniform(0.0, 120.0, n_req)))
    # Half the requests appear right in front of a vehicle that starts a hair from a junction.
    near = [int(net.edge_to[p.edge]) for p in start if p.edge >= 0] or [0]
    orig = tuple(node_point(int(rng.choice(near)) if rng.random() < 0.5 else int(n))
                 for n in rng.integers(0, net.n_nodes, n_req))
    dest = tuple(node_point(int((o.node + 1 + k) % net.n_nodes)) for o, k in
                 zip(orig, rng.integers(0, net.n_nodes - 1, n_req), strict=True))
    params = PRESETS[preset].replace(reward_mode=mode, replan_on_zeta=replan)
    hover = [j for j, p in enumerate(start) if p.edge >= 0] or [0]
    solver = KeepIdle({int(rng.choice(hover))}) if adversary else "fast"
    pol = RHCPolicy(params, solver=solver)
    obj = Objective(omega=float(rng.choice([0.05, 0.5, 0.95])))
    res = simulate(net, fleet, Requests(times, orig, dest), pol, obj,
                   stop=StopRule(end_time=3600.0), seed=seed, check=True, monitor=batch_limit(20_000))
    return res


@pytest.mark.parametrize("preset", sorted(PRESETS))
@pytest.mark.parametrize("mode", [RewardMode.R2, RewardMode.R1])
@pytest.mark.parametrize("replan", [True, False])
def test_random_short_runs_advance_time(preset: str, mode: RewardMode, replan: bool) -> None:
    """Seeded random runs of each preset (and the chosen one with the new readings on) on a 3x3 grid,
    2-3 vehicles, some a hair from a junction with requests right there, one of those kept idle in
    every other run: each ends, and wake-ups stay within a small multiple of the other events.

    A wake-up is the only epoch that no simulator event causes; each one is followed by a vehicle
    having driven to a target point, so their number is bounded by the events and the stops passed.
    """
    for k in range(3):
        seed = 1000 * k + 17 * (mode is RewardMode.R1) + 3 * replan + sorted(PRESETS).index(preset)
        res = _random_run(seed, preset, mode, replan, adversary=k % 2 == 1)
        assert str(res.end_reason) in ("end time reached", "no more events"), res.end_reason
        ev = res.events
        wakes = int((ev["event"] == "wake").sum())
        others = len(ev) - wakes
        assert wakes <= 20 * max(others, 1), (seed, wakes, others)
        full = res.decisions[res.decisions["kind"] == "full"]
        if len(full):
            steps = np.diff(full["time"].to_numpy())
            # No run of 50 consecutive full solves within a millisecond of simulated time.
            assert not any((steps[i : i + 50] < 1e-3).all() for i in range(max(0, len(steps) - 50))), seed
