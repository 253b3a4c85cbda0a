"""The decision contract across engines: every conformance case refused alike by the built-in and the sumo engine."""

from __future__ import annotations

import importlib.util

import pytest

from rsopt.core.errors import PolicyError
from rsopt.core.methods import make_policy
from rsopt.engines.conformance import CASES, FaultyPolicy, refusal, run_scenario, scenarios

HAVE_LIBSUMO = importlib.util.find_spec("libsumo") is not None
SUMO = [pytest.mark.sumo, pytest.mark.skipif(not HAVE_LIBSUMO, reason="libsumo is not installed")]


def _under_both(items: list, ids: list[str]) -> list[object]:
    """Each item under the built-in engine and, marked, under the sumo engine."""
    out = []
    for item, name in zip(items, ids, strict=True):
        out.append(pytest.param(item, "builtin", id=f"{name}-builtin"))
        out.append(pytest.param(item, "sumo", marks=SUMO, id=f"{name}-sumo"))
    return out


SCENARIOS = scenarios()
CASE_PARAMS = _under_both(list(CASES), [c.name for c in CASES])
SCENARIO_PARAMS = _under_both(SCENARIOS, [s.name for s in SCENARIOS])


@pytest.mark.parametrize(("case", "engine"), CASE_PARAMS)
def test_bad_decision_is_refused_with_the_contract_message(case, engine):
    """Each engine raises the case's PolicyError, word for word, at the case's bad decision."""
    assert refusal(case, engine) == case.message


def test_cases_are_distinct_and_name_their_policy():
    """Case names are unique, each message names the case's bad policy, and no two messages are alike."""
    names = [c.name for c in CASES]
    assert len(set(names)) == len(names)
    assert len({c.message for c in CASES}) == len(CASES)
    for c in CASES:
        assert c.message.startswith(f"policy {c.policy_name!r}: ")


@pytest.mark.parametrize(("scenario", "engine"), SCENARIO_PARAMS)
def test_the_bad_policies_serve_correctly_until_their_fault(scenario, engine):
    """Without a fault, the cases' serving rule runs every scenario to its end and delivers: the refusals come
    from the faults alone."""
    result = run_scenario(scenario, FaultyPolicy("serve", lambda state, events: None), engine)
    assert (result.events["event"] == "dropoff").sum() >= 1
    assert result.decisions["kind"].eq("serve").all()


@pytest.mark.parametrize(("scenario", "engine"), SCENARIO_PARAMS)
def test_a_good_policy_passes_every_scenario(scenario, engine):
    """``nearest`` runs every conformance scenario under the invariant checks without a PolicyError."""
    try:
        result = run_scenario(scenario, make_policy("nearest"), engine)
    except PolicyError as exc:  # pragma: no cover - the assertion's message
        pytest.fail(f"nearest broke the contract: {exc}")
    assert (result.events["event"] == "dropoff").sum() >= 1
