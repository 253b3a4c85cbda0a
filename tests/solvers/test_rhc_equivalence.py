"""Whole-run equivalence: rhc-enum, rhc-milp and rhc take the same decisions, so passengers fare the same."""

from __future__ import annotations

import pytest

from rsopt import instances
from rsopt.core.methods import make_policy
from rsopt.core.metrics import passenger_table
from rsopt.core.model import Objective
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from rsopt.solvers.rhc import RHCParams, RHCPolicy
from rsopt.solvers.subproblem import RewardMode


def _run(instance: str, policy, *, vehicles: int, deliveries: int, seed: int = 1, omega: float = 0.5):
    inst = instances.get(instance)
    stop = StopRule(deliveries=deliveries, warmup=0.0)
    return simulate(inst.network, inst.make_fleet(seed, vehicles=vehicles),
                    inst.make_requests(seed, until_s=3 * 3600.0), policy, Objective(omega=omega), stop=stop,
                    seed=seed, check=True)


@pytest.mark.parametrize("mode", [RewardMode.R2, RewardMode.R1])
def test_three_solvers_same_run_with_lexmin(mode: RewardMode) -> None:
    """With lexicographic tie-breaking the three solvers give identical event logs, in both reward modes."""
    logs = {}
    for solver in ("enum", "milp", "fast"):
        res = _run("grid-11", RHCPolicy(RHCParams(reward_mode=mode, lexmin=True), solver=solver),
                   vehicles=4, deliveries=8)
        logs[solver] = res
        assert len(res.measured) == 8
    ref = logs["enum"].events
    for solver in ("milp", "fast"):
        assert logs[solver].events.equals(ref), solver
    full = logs["enum"].decisions
    assert (full["kind"] == "full").sum() > 50  # the runs exercise many full solves


def test_registered_methods_same_passenger_outcomes() -> None:
    """The registered methods, as users run them, give the same passenger table on nyc-10x10."""
    tables = {}
    for method in ("rhc-enum", "rhc"):
        res = _run("nyc-10x10", make_policy(method), vehicles=8, deliveries=25)
        tables[method] = passenger_table(res).to_csv(index=False)
    assert tables["rhc"] == tables["rhc-enum"]
