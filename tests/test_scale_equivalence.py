"""The fast paths (RHC subproblem building, GH pruning) take the reference mode's decisions exactly."""

from __future__ import annotations

import pytest

import instances
from rsopt.methods import make_policy
from rsopt.metrics import passenger_table
from rsopt.model import Objective
from rsopt.simulator import RunResult, StopRule, simulate

#: Columns of the decision log that hold wall-clock times (the only ones allowed to differ).
TIMING = ("wall_s", "build_s", "solve_s")

#: (instance, fleet size or None for the instance's, rate per minute or None, stop rule).
CASES = [
    ("grid-11", None, None, StopRule(deliveries=15, warmup=0.0)),
    ("nyc-10x10", None, None, StopRule(deliveries=15, warmup=0.0)),
    ("aa-downtown", None, None, StopRule(deliveries=15, warmup=0.0)),
    ("nyc-midtown", 100, 12.0, StopRule(end_time=240.0, warmup=0.0)),
]


def _run(instance: str, method: str, reference: bool, vehicles: int | None, rate: float | None,
         stop: StopRule, seed: int) -> RunResult:
    inst = instances.get(instance)
    policy = make_policy(method)
    policy.reference = reference  # type: ignore[attr-defined]
    return simulate(inst.network, inst.make_fleet(seed, vehicles=vehicles),
                    inst.make_requests(seed, rate_per_min=rate, until_s=3 * 3600.0), policy, Objective(),
                    stop=stop, seed=seed)


@pytest.mark.parametrize("method", ["rhc", "rhc-paper", "gh"])
@pytest.mark.parametrize(("instance", "vehicles", "rate", "stop"), CASES, ids=[c[0] for c in CASES])
def test_fast_equals_reference(instance: str, vehicles: int | None, rate: float | None, stop: StopRule,
                               method: str) -> None:
    """A seeded short run gives the same event log, decision log and passenger table in both modes."""
    seed = 3
    fast = _run(instance, method, False, vehicles, rate, stop, seed)
    ref = _run(instance, method, True, vehicles, rate, stop, seed)
    assert len(ref.decisions) > 10  # the run exercises the policy
    assert fast.events.equals(ref.events)
    keep = [c for c in ref.decisions.columns if c not in TIMING]
    assert fast.decisions[keep].equals(ref.decisions[keep])
    assert passenger_table(fast).to_csv(index=False) == passenger_table(ref).to_csv(index=False)


def test_reference_flag_is_not_a_recorded_parameter() -> None:
    """The reference mode is a switch of the implementation, not of the method: runs keep their keys."""
    for method in ("rhc", "rhc-paper", "gh"):
        fast, ref = make_policy(method), make_policy(method)
        ref.reference = True  # type: ignore[attr-defined]
        assert fast.parameters == ref.parameters
