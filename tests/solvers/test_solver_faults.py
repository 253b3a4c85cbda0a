"""Solver faults are survived: a failed, infeasible, crashing or missing solver falls back and is counted."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from rsopt import instances
from rsopt.cli import main
from rsopt.core.metrics import passenger_table, summarize
from rsopt.core.model import Objective
from rsopt.core.records import RunResult, StopRule
from rsopt.core.status import SolveStatus
from rsopt.engines.builtin import simulate
from rsopt.solvers.rhc import CHOSEN, RHCPolicy
from rsopt.solvers.subproblem import Solution, Subproblem

OBJ = Objective()


class FailingSolver:
    """Returns ``status`` (or raises ``exc``) on every ``every``-th solve and solves exactly otherwise."""

    name = "failing"

    def __init__(self, status: SolveStatus = SolveStatus.ERROR, exc: Exception | None = None,
                 every: int = 1) -> None:
        from rsopt.solvers.registry import load_solvers

        self.status, self.exc, self.every, self.calls = status, exc, every, 0
        self.exact = load_solvers()["fast"]()

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        self.calls += 1
        if self.calls % self.every == 0:
            if self.exc is not None:
                raise self.exc
            return Solution(choice=np.full(problem.n_vehicles, -1), value=float("nan"), status=self.status,
                            stats={"cvxpy_status": "time limit reached"})
        return self.exact.solve(problem, lexmin=lexmin)


def _run(policy: Any, deliveries: int = 12) -> RunResult:
    inst = instances.get("grid-11")
    return simulate(inst.network, inst.make_fleet(1), inst.make_requests(1, until_s=4 * 3600.0), policy, OBJ,
                    stop=StopRule(deliveries=deliveries, warmup=600.0), seed=1)


def _outcomes(res: RunResult) -> pd.DataFrame:
    return passenger_table(res)[["passenger", "status", "wait_s", "travel_s"]]


@pytest.fixture(scope="module")
def reference() -> RunResult:
    return _run(RHCPolicy(CHOSEN, solver="fast", name="rhc"))


@pytest.mark.parametrize(("status", "exc"), [
    (SolveStatus.ERROR, None),  # what a HiGHS time limit maps to (rsopt.solvers.milp.CvxpyMilpSolver)
    (SolveStatus.INFEASIBLE, None),
    (SolveStatus.TOO_LARGE, None),
    (SolveStatus.OPTIMAL, RuntimeError("HiGHS crashed")),
], ids=["error", "infeasible", "too-large", "crash"])
def test_rhc_falls_back_to_the_exact_assignment_path(status: SolveStatus, exc: Exception | None,
                                                     reference: RunResult) -> None:
    """A failed or crashing solve is decided by the exact fast solver: same outcomes, every fallback counted."""
    solver = FailingSolver(status, exc, every=2)
    res = _run(RHCPolicy(CHOSEN, solver=solver, name="rhc"))
    pd.testing.assert_frame_equal(_outcomes(res), _outcomes(reference))
    s = summarize(res, passenger_table(res))
    assert s["fallbacks"] == solver.calls // 2 > 0
    assert (res.decisions["fallback"].dropna() == "fast").all()
    assert any("solver faults survived" in n for n in s["notes"])


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
def test_a_highs_time_limit_falls_back(reference: RunResult) -> None:
    """rhc-milp with a HiGHS time limit too short to solve anything: every full solve falls back, same outcomes."""
    from rsopt.solvers.milp import CvxpyMilpSolver

    res = _run(RHCPolicy(CHOSEN, solver=CvxpyMilpSolver(time_limit=1e-9), name="rhc-milp"))
    pd.testing.assert_frame_equal(_outcomes(res), _outcomes(reference))
    faults = res.decisions["fault"].dropna()
    assert len(faults) > 0 and faults.str.startswith("solver 'milp' returned error").all()


def test_rhc_keeps_current_targets_when_the_fallback_fails_too(monkeypatch: pytest.MonkeyPatch) -> None:
    """When the fallback also fails the vehicles keep their targets, and the run still goes on to its end."""
    import rsopt.solvers.rhc.policy

    monkeypatch.setattr(rsopt.solvers.rhc.policy, "_registered_solvers",
                        lambda: {"fast": lambda: FailingSolver(exc=RuntimeError("down"))})
    res = _run(RHCPolicy(CHOSEN, solver=FailingSolver(every=3), name="rhc"), deliveries=5)
    assert str(res.end_reason) == "5 measured deliveries"
    kept = res.decisions[res.decisions["fallback"] == "keep"]
    assert len(kept) > 0 and (kept["changes"].isna()).all()
    assert kept["fault"].str.contains("'fast' failed too").all()


def test_rhc_with_an_uninstalled_solver_runs_on_the_fallback(monkeypatch: pytest.MonkeyPatch,
                                                             reference: RunResult) -> None:
    """rhc-milp without cvxpy/highspy: every full solve is a counted fallback to the exact fast path."""
    import rsopt.solvers.rhc.policy
    from rsopt.solvers.registry import load_solvers

    registry = {k: v for k, v in load_solvers().items() if k != "milp"}
    monkeypatch.setattr(rsopt.solvers.rhc.policy, "_registered_solvers", lambda: registry)
    res = _run(RHCPolicy(CHOSEN, solver="milp", name="rhc-milp"))
    pd.testing.assert_frame_equal(_outcomes(res), _outcomes(reference))
    full = res.decisions[res.decisions["kind"] == "full"]
    assert (full["fallback"] == "fast").all()
    assert full["fault"].str.contains("not installed").all()


def test_fh_milp_keeps_plans_when_highs_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    """fh-milp with every HiGHS solve failing keeps the current plans and still reaches its end time."""
    import rsopt.baselines.fh_milp as fh

    def failing(*args: Any, **kwargs: Any) -> Any:
        raise RuntimeError("fh-milp: HiGHS returned status 'infeasible' on 3 columns")

    monkeypatch.setattr(fh, "solve_columns", failing)
    inst = instances.get("grid-11")
    res = simulate(inst.network, inst.make_fleet(1), inst.make_requests(1, until_s=900.0), fh.make_fh_milp(), OBJ,
                   stop=StopRule(end_time=900.0), seed=1)
    assert str(res.end_reason) == "end time reached"
    s = summarize(res, passenger_table(res))
    periodic = res.decisions[res.decisions["kind"] == "periodic"]
    assert s["fallbacks"] == len(periodic) > 0
    assert s["delivered"] == 0  # nobody is ever assigned: the safe decision, not a crash


def test_fallbacks_reach_summary_json_and_the_printed_notes(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """`rsopt run` with a missing solver writes a `fallbacks` count in summary.json and prints the note."""
    import rsopt.solvers.rhc.policy
    from rsopt.solvers.registry import load_solvers

    registry = {k: v for k, v in load_solvers().items() if k != "milp"}
    monkeypatch.setattr(rsopt.solvers.rhc.policy, "_registered_solvers", lambda: registry)
    code = main(["run", "--instance", "grid-11", "--method", "rhc-milp", "--deliveries", "5", "--quiet",
                 "--out", str(tmp_path / "r")])
    out = capsys.readouterr().out
    assert code == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["fallbacks"] > 0
    assert "solver faults survived" in out
