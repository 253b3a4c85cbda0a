"""Conformance suite of the RHC subproblem solvers (docs/formulation.md, "The subproblem").

Every solver in the registry runs the same cases: hand-built subproblems with hand-computed optima
(the hand-checked oracles O1, O3, O4, O6 of tests/solvers/test_rhc_oracles.py and edge cases), seeded random ones
from every profile of ``rsopt.solvers.random_subproblems``, hypothesis-driven random ones (both reward modes) and
any subproblems captured from simulated states in ``tests/data/subproblems/*.npz`` (written by
``rsopt.solvers.random_subproblems.save_cases``). Each asserts the optimal value (rel 1e-7, and equal to
``Subproblem.value`` of the returned choice) and, with ``lexmin=True``, the lexicographic-minimum
decision, against enumeration; enumeration itself is checked against a brute force over
``Subproblem.value``.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import rsopt.solvers.assignment as assignment
import rsopt.solvers.enumeration as enumeration
import rsopt.solvers.milp as milp
from rsopt.core.errors import InputError
from rsopt.core.status import SolveStatus
from rsopt.core.tolerance import tolerance
from rsopt.solvers.assignment import AssignmentSolver, r1_candidate_values
from rsopt.solvers.enumeration import EnumerationSolver
from rsopt.solvers.milp import CvxpyMilpSolver, formulate, map_status
from rsopt.solvers.random_subproblems import (
    PROFILES,
    fleet_subproblem,
    load_cases,
    random_subproblem,
    save_cases,
    subproblem_from_options,
)
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.subproblem import FREE, RewardMode, Subproblem, SubproblemTooLarge
from tests.support.paths import TEST_DATA

SOLVERS = load_solvers()
NAMES = sorted(SOLVERS)
INSTANCES = {name: factory() for name, factory in SOLVERS.items()}
ORACLE = EnumerationSolver()
CASE_DIR = TEST_DATA / "subproblems"
CAPTURED = [p for f in sorted(CASE_DIR.glob("*.npz")) for p in load_cases(f)]


def brute_force(problem: Subproblem) -> tuple[float, np.ndarray]:
    """Optimum and lexicographic-minimum optimal choice by looping over ``Subproblem.value``."""
    per_vehicle = [
        [*range(int(problem.pair_offset[j]), int(problem.pair_offset[j] + problem.pair_count[j]))]
        + ([-1] if problem.options[j] > problem.pair_count[j] else [])
        for j in range(problem.n_vehicles)
    ]
    scored = []
    for c in itertools.product(*per_vehicle):
        try:
            scored.append((np.array(c, dtype=np.int64), problem.value(np.array(c, dtype=np.int64))))
        except ValueError:
            continue  # two vehicles on one pickup
    best = max(v for _, v in scored)
    return best, next(c for c, v in scored if v >= best - tolerance(best))


def assert_conforms(problem: Subproblem, names: list[str] = NAMES) -> None:
    """Every named solver matches enumeration in value and, with lexmin, in decision."""
    oracle = ORACLE.solve(problem)
    if problem.joint_choices <= 300:
        best, choice = brute_force(problem)
        assert best - 1.000001 * tolerance(best) <= oracle.value <= best  # within eps of the best
        np.testing.assert_array_equal(oracle.choice, choice)
    for name in names:
        for lexmin in (False, True):
            sol = INSTANCES[name].solve(problem, lexmin=lexmin)
            where = f"{name} lexmin={lexmin} on {problem!r}"
            assert sol.status is SolveStatus.OPTIMAL, where
            assert sol.choice.dtype.kind == "i" and sol.choice.shape == (problem.n_vehicles,), where
            assert sol.value == pytest.approx(oracle.value, rel=1e-7, abs=1e-7), where
            assert sol.value == pytest.approx(problem.value(sol.choice), rel=1e-7, abs=1e-7), where
            if lexmin:
                np.testing.assert_array_equal(sol.choice, oracle.choice, err_msg=where)


# --- hand-built cases with hand-computed optima --------------------------------------------------------

MU = 0.05  # oracle profile: omega = 0.5, W_max = Y_max = 10, T = 100, lambda = 1
BOTH = ("r2", "r1")


def o6(omega: float) -> list[list[tuple[int, int, float, float, float]]]:
    """O6: vehicle at 2 on line 0..4, onboard 1 -> node 4, waiting 2 at node 0."""
    mu_w, mu_y = omega / 10, (1 - omega) / 10
    drop = (0, 1, mu_y * 98, mu_w * 94, 2.0)  # drop 1 at tau 2, then pick 2 at tau 6
    pick = (1, 2, mu_w * 98, mu_y * 94, 2.0)  # pick 2 at tau 2, then drop 1 at tau 6
    return [[drop, pick]]


O3 = [[(1, 0, MU * 98, 0.0, 2.0)], [(1, 0, MU * 96, 0.0, 4.0)]]

#: name -> (options per vehicle, reward modes, optimal value, lexicographic-minimum choice)
HAND = {
    # O1: one vehicle, pick a at distance 3: r = 0.05 * 97.
    "O1": ([[(1, 0, MU * 97, 0.0, 3.0)]], BOTH, 4.85, [0]),
    # O3: vehicles at 0 and 6, a at 2: exclusive optimum (a, IDLE) = 4.90, not (a, a) = 9.70.
    "O3": (O3, BOTH, 4.90, [0, -1]),
    # O4: full vehicle, S = {drop 1}: 4.90 now, drop 2 at tau 7 later: 4.65.
    "O4": ([[(0, 1, MU * 98, MU * 93, 2.0)]], BOTH, 9.55, [0]),
    "O6 omega=0.95 picks": (o6(0.95), BOTH, 9.78, [1]),
    "O6 omega=0.05 drops": (o6(0.05), BOTH, 9.78, [0]),
    "O6 omega=0.5 tie drops": (o6(0.5), BOTH, 9.60, [0]),
    "no vehicles": ([], BOTH, 0.0, []),
    "no options": ([[], [], []], BOTH, 0.0, [-1, -1, -1]),
    "one vehicle, all negative": ([[(0, 5, -1.0, 0.5, 3.0), (1, 0, 0.2, -0.3, 1.0)]], BOTH, 0.0, [-1]),
    # All full: drops only; R2 gives each vehicle its best drop.
    "all full R2": ([[(0, 7, 1.0, 0.0, 5.0), (0, 8, 2.0, 0.0, 5.0)], [(0, 9, 3.0, 0.0, 6.0)]], ("r2",), 5.0, [1, 2]),
    # R1, same data: only the earliest r counts, so vehicle 1's drop (r = 3) alone beats both busy.
    "all full R1": ([[(0, 7, 1.0, 0.0, 5.0), (0, 8, 2.0, 0.0, 5.0)], [(0, 9, 3.0, 0.0, 6.0)]], ("r1",), 3.0, [-1, 2]),
    # A tie on one pickup: vehicle 0 (lowest index) takes it.
    "tie on a pickup": ([[(1, 0, 2.0, 1.0, 4.0)], [(1, 0, 2.0, 1.0, 4.0)]], ("r2",), 3.0, [0, -1]),
    # Vehicle 0 leaves the shared pickup a to vehicle 1: (b, a) = 6 beats (a, IDLE) = 3.
    "exclusivity moves vehicle 0": (
        [[(1, 0, 2.0, 1.0, 4.0), (1, 1, 2.0, 1.0, 4.0)], [(1, 0, 2.0, 1.0, 4.0)]],
        ("r2",),
        6.0,
        [1, 2],
    ),
    # Within eps = 1e-9 * 3 is a tie (the first option wins); 1e-7 above is not.
    "near tie within eps": (
        [[(1, 0, 2.0, 0.0, 1.0), (1, 1, 2.0 + 1e-10, 0.0, 1.0)], [(1, 2, 1.0, 0.0, 2.0)]],
        ("r2",),
        3.0,
        [0, 2],
    ),
    "near tie beyond eps": (
        [[(1, 0, 2.0, 0.0, 1.0), (1, 1, 2.0 + 1e-7, 0.0, 1.0)], [(1, 2, 1.0, 0.0, 2.0)]],
        ("r2",),
        3.0 + 1e-7,
        [1, 2],
    ),
    # The same through exclusivity: (a, b) = 3 against (b, a) = 3 + 1e-10 (a tie) or 3 + 1e-7 (not).
    "coupled near tie within eps": (
        [[(1, 0, 2.0, 0.0, 1.0), (1, 1, 2.0 + 1e-10, 0.0, 1.0)], [(1, 0, 1.0, 0.0, 2.0), (1, 1, 1.0, 0.0, 2.0)]],
        ("r2",),
        3.0,
        [0, 3],
    ),
    "coupled near tie beyond eps": (
        [[(1, 0, 2.0, 0.0, 1.0), (1, 1, 2.0 + 1e-7, 0.0, 1.0)], [(1, 0, 1.0, 0.0, 2.0), (1, 1, 1.0, 0.0, 2.0)]],
        ("r2",),
        3.0 + 1e-7,
        [1, 2],
    ),
    # R1: both busy is F0 + F1 + r of vehicle 1 (tau 1) = 8, more than 7 (vehicle 1) or 6 (vehicle 0).
    "R1 earliest reward": ([[(1, 0, 5.0, 1.0, 2.0)], [(1, 1, 4.0, 3.0, 1.0)]], ("r1",), 8.0, [0, 1]),
    # R1 with equal tau: ≺ falls back to the vehicle index, so vehicle 0's r = 1 would count; idling
    # vehicle 0 lets vehicle 1's r = 5 count.
    "R1 tau tie by vehicle": ([[(1, 0, 1.0, 0.0, 2.0)], [(1, 1, 5.0, 0.0, 2.0)]], ("r1",), 5.0, [-1, 1]),
    # R1 tie: (a, b) and (a, IDLE) are both 5; vehicle 1 takes b (before IDLE in key order).
    "R1 tie keeps vehicle 1 busy": ([[(1, 0, 5.0, 0.0, 2.0)], [(1, 1, 1.0, 0.0, 2.0)]], ("r1",), 5.0, [0, 1]),
}
# Vehicles without IDLE (loaded_never_idle): they must take a pair, even one worth < 0.
HAND_IDLE = {
    # Vehicle 0 must move: the drop (-1) frees pickup a for vehicle 1 (3): 2 beats (a, IDLE) = 1;
    # in R1 vehicle 1's a (τ 2) is the earliest of (d, a): 3.
    "no IDLE R2": [False, True],
    "no IDLE R1": [False, True],
    # One vehicle that must move, every option negative in total: the least bad, -0.1.
    "no IDLE, all negative": [False],
    # R1: vehicle 0 must drop at τ 1, so its r = 1 is the earliest; vehicle 1's r = 5 cannot count.
    "no IDLE R1 earliest": [False, True],
}
_NO_IDLE = [[(0, 5, -1.0, 0.0, 5.0), (1, 0, 1.0, 0.0, 1.0)], [(1, 0, 3.0, 0.0, 2.0)]]
HAND.update({
    "no IDLE R2": (_NO_IDLE, ("r2",), 2.0, [0, 2]),
    "no IDLE R1": (_NO_IDLE, ("r1",), 3.0, [0, 2]),
    "no IDLE, all negative": ([[(0, 5, -1.0, 0.5, 3.0), (1, 0, 0.2, -0.3, 1.0)]], BOTH, -0.1, [1]),
    "no IDLE R1 earliest": ([[(0, 5, 1.0, 0.0, 1.0)], [(1, 0, 5.0, 0.0, 2.0)]], ("r1",), 1.0, [0, 1]),
})
HAND_CASES = [(case, mode) for case, (_, modes, _, _) in HAND.items() for mode in modes]


def hand(case: str, mode: str = "r2") -> Subproblem:
    return subproblem_from_options(HAND[case][0], reward_mode=mode, idle=HAND_IDLE.get(case))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(("case", "mode"), HAND_CASES)
def test_hand_built_optima(name: str, case: str, mode: str) -> None:
    """Each solver finds the hand-computed optimum and lexicographic-minimum decision."""
    _, _, value, choice = HAND[case]
    problem = hand(case, mode)
    for lexmin in (False, True):
        sol = INSTANCES[name].solve(problem, lexmin=lexmin)
        assert sol.status is SolveStatus.OPTIMAL
        assert sol.value == pytest.approx(value, rel=1e-9, abs=1e-12)
        if lexmin or name == "enum":
            np.testing.assert_array_equal(sol.choice, choice)


@pytest.mark.parametrize(("case", "mode"), HAND_CASES)
def test_hand_built_cases_agree_with_brute_force(case: str, mode: str) -> None:
    """The hand-computed answers are those of a brute force over ``Subproblem.value``."""
    _, _, value, choice = HAND[case]
    best, lex = brute_force(hand(case, mode))
    assert best == pytest.approx(value, rel=1e-9, abs=1e-12)
    np.testing.assert_array_equal(lex, choice)


def test_o3_without_exclusivity_would_double_count() -> None:
    """O3: the forbidden joint choice (a, a) would be worth 9.70 and is rejected by the data type."""
    problem = hand("O3")
    with pytest.raises(ValueError, match="two vehicles"):
        problem.value(np.array([0, 1]))
    assert float(np.sum(problem.r + problem.F)) == pytest.approx(9.70)


# --- random cases ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("mode", ["r2", "r1"])
def test_seeded_profiles(profile: str, mode: str) -> None:
    """Seeded random subproblems of every edge-case profile, both modes."""
    rng = np.random.default_rng([7, PROFILES.index(profile), mode == "r1"])
    for _ in range(12):
        assert_conforms(random_subproblem(rng, profile=profile, reward_mode=mode))


@st.composite
def subproblems(draw: st.DrawFn, mode: str, max_vehicles: int = 4, max_waiting: int = 4) -> Subproblem:
    """Small random subproblems: ties, magnitudes, negative values, full vehicles, shared τ̂."""
    n_veh = draw(st.integers(0, max_vehicles))
    n_wait = draw(st.integers(0, max_waiting))
    style = draw(st.sampled_from(["ties", "floats", "scale"]))
    shared_tau = draw(st.booleans())  # a pickup's τ̂ equal for every vehicle: ≺ ties across vehicles
    tie_values = st.sampled_from([0.0, 1.0, 2.0, 3.5])
    floats = st.floats(-2.0, 10.0, allow_nan=False, allow_infinity=False, allow_subnormal=False)

    def coef() -> float:
        if style == "ties":
            return draw(tie_values)
        if style == "scale":
            return draw(st.floats(0.0, 1.0)) * 10.0 ** draw(st.sampled_from([-6, -3, 0, 3, 6]))
        return draw(floats)

    def tau() -> float:
        return draw(st.sampled_from([1.0, 2.0, 3.0]) if style == "ties" else st.floats(0.0, 100.0))

    wait_tau = [tau() for _ in range(n_wait)]
    options = []
    idle = []
    onboard = 100
    for _ in range(n_veh):
        full = draw(st.booleans())
        opts = []
        for _ in range(draw(st.integers(0, 2))):
            opts.append((0, onboard, coef(), coef(), tau()))
            onboard += 1
        if n_wait and not full:
            for i in draw(st.lists(st.integers(0, n_wait - 1), unique=True, max_size=3)):
                opts.append((1, i, coef(), coef(), wait_tau[i] if shared_tau else tau()))
        options.append(opts)
        # A vehicle with a drop may lack IDLE (loaded_never_idle).
        idle.append(not (any(o[0] == 0 for o in opts) and draw(st.booleans())))
    return subproblem_from_options(options, reward_mode=mode, idle=idle)


HYPOTHESIS = settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@HYPOTHESIS
@given(subproblems("r2"))
def test_random_r2(problem: Subproblem) -> None:
    """Hypothesis R2 cases: every solver matches enumeration (500 cases)."""
    assert_conforms(problem)


@HYPOTHESIS
@given(subproblems("r1"))
def test_random_r1(problem: Subproblem) -> None:
    """Hypothesis R1 cases: every solver matches enumeration (500 cases)."""
    assert_conforms(problem)


@pytest.mark.slow
@settings(max_examples=4000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["r1", "r2"]).flatmap(lambda m: subproblems(m, max_vehicles=6, max_waiting=6)))
def test_random_many_slow(problem: Subproblem) -> None:
    """More and larger hypothesis cases, both modes."""
    assert_conforms(problem)


@settings(max_examples=150, deadline=None)
@given(subproblems("r2"))
def test_r2_lp_relaxation_is_integral(problem: Subproblem) -> None:
    """MILP-R2 is totally unimodular: HiGHS's LP relaxation optimum is integral and optimal."""
    if problem.n_pairs == 0:
        return
    form = formulate(problem, relax=True)
    form.problem.solve(solver=cp.HIGHS)
    assert map_status(form.problem.status) is SolveStatus.OPTIMAL
    x = np.asarray(form.x.value)
    np.testing.assert_allclose(x, np.round(x), atol=1e-9)
    assert form.problem.value == pytest.approx(ORACLE.solve(problem).value, rel=1e-7, abs=1e-7)


@settings(max_examples=150, deadline=None)
@given(subproblems("r1"))
def test_r1_milp_equals_best_assignment(problem: Subproblem) -> None:
    """The R1 MILP optimum equals the best of the |Π|+1 assignments of the decomposition."""
    values = r1_candidate_values(problem)
    assert len(values) == problem.n_pairs + 1
    sol = INSTANCES["milp"].solve(problem)
    assert sol.value == pytest.approx(values.max(), rel=1e-7, abs=1e-7)


def test_r1_prefix_form_matches_explicit() -> None:
    """The linear-size prefix-sum rows of MILP-R1 give the same optima as the literal E rows."""
    rng = np.random.default_rng(11)
    prefix = CvxpyMilpSolver(r1_earlier="prefix")
    for _ in range(40):
        problem = random_subproblem(rng, reward_mode="r1")
        for lexmin in (False, True):
            a = prefix.solve(problem, lexmin=lexmin)
            b = ORACLE.solve(problem)
            assert a.value == pytest.approx(b.value, rel=1e-7, abs=1e-7)
            if lexmin:
                np.testing.assert_array_equal(a.choice, b.choice)


@pytest.mark.parametrize("case", range(len(CAPTURED)))
def test_captured_cases(case: int) -> None:
    """Subproblems captured from simulated states of real instances (tests/data/subproblems)."""
    assert_conforms(CAPTURED[case])


def test_case_files_round_trip(tmp_path: Path) -> None:
    """save_cases / load_cases give back the same subproblems."""
    rng = np.random.default_rng(3)
    problems = [random_subproblem(rng) for _ in range(20)] + [subproblem_from_options([])]
    save_cases(tmp_path / "cases.npz", problems)
    back = load_cases(tmp_path / "cases.npz")
    assert len(back) == len(problems)
    for a, b in zip(problems, back, strict=True):
        assert a.reward_mode is b.reward_mode
        for field in ("vehicles", "pair_vehicle", "pair_kind", "pair_passenger", "r", "F", "tau", "idle"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a subproblem case file"):
        load_cases(tmp_path / "bad.npz")


# --- fleet-shaped cases, and the two matching back ends of the fast path -------------------------------


@pytest.mark.parametrize("mode", ["r2", "r1"])
def test_fleet_subproblems_fast_equals_milp(mode: str) -> None:
    """On fleet-shaped subproblems (shared nearby pickups) the fast path equals the MILP."""
    rng = np.random.default_rng(5)
    sizes = (40, 40, 60) if mode == "r2" else (6, 8, 10)
    for k, n in enumerate(sizes):
        problem = fleet_subproblem(rng, n, reward_mode=mode, loaded_never_idle=k == 1)
        fast = INSTANCES["fast"].solve(problem)
        ref = INSTANCES["milp"].solve(problem)
        assert fast.value == pytest.approx(ref.value, rel=1e-7)
        if mode == "r1":
            assert fast.value == pytest.approx(r1_candidate_values(problem).max(), rel=1e-9)


def test_sparse_matching_back_end(monkeypatch: pytest.MonkeyPatch) -> None:
    """With every assignment sent to the sparse matching, the fast path still matches enumeration."""
    monkeypatch.setattr(assignment, "DENSE_CELLS", 0)
    rng = np.random.default_rng(13)
    for _ in range(150):
        assert_conforms(random_subproblem(rng), names=["fast"])
    for _ in range(40):
        assert_conforms(random_subproblem(rng, profile="no_idle"), names=["fast"])
    for loaded_never_idle in (False, True):
        big = fleet_subproblem(rng, 300, loaded_never_idle=loaded_never_idle)
        monkeypatch.setattr(assignment, "DENSE_CELLS", 0)
        sparse_value = AssignmentSolver().solve(big).value
        monkeypatch.setattr(assignment, "DENSE_CELLS", 10**9)
        assert AssignmentSolver().solve(big).value == pytest.approx(sparse_value, rel=1e-12)


def test_fast_r1_bounds_prune_candidates() -> None:
    """The R1 decomposition solves far fewer than |Π|+1 assignments on a fleet subproblem."""
    problem = fleet_subproblem(np.random.default_rng(2), 100, reward_mode="r1")
    sol = AssignmentSolver().solve(problem)
    assert sol.stats["assignments"] < problem.n_pairs / 4
    assert sol.value == pytest.approx(r1_candidate_values(problem).max(), rel=1e-9)


# --- enumeration: size limit, chunks -------------------------------------------------------------------


def test_enumeration_refuses_large_subproblems() -> None:
    """Above its limit enumeration raises SubproblemTooLarge naming the size and the limit."""
    problem = subproblem_from_options([[(1, i, 1.0, 0.0, 1.0) for i in range(3)] for _ in range(3)])
    assert problem.joint_choices == 64
    with pytest.raises(SubproblemTooLarge, match=r"64 joint choices .* limit of 63"):
        EnumerationSolver(limit=63).solve(problem)
    assert EnumerationSolver(limit=64).solve(problem).value == pytest.approx(3.0)
    assert issubclass(SubproblemTooLarge, InputError)


@pytest.mark.parametrize("limit", [0, -5, 2.5, True, "10"])
def test_enumeration_rejects_bad_limit(limit: object) -> None:
    """The enumeration limit must be an integer >= 1."""
    with pytest.raises(ValueError, match="limit must be an integer >= 1"):
        EnumerationSolver(limit=limit)  # type: ignore[arg-type]


def test_enumeration_in_many_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tiny chunks (the optimum far from the first) give the same answers as one chunk."""
    monkeypatch.setattr(enumeration, "_CHUNK_CELLS", 7)
    rng = np.random.default_rng(17)
    for _ in range(60):
        problem = random_subproblem(rng, max_vehicles=5)
        sol = EnumerationSolver().solve(problem)
        best, choice = brute_force(problem)
        assert sol.value == pytest.approx(best, rel=1e-12, abs=1e-12)
        np.testing.assert_array_equal(sol.choice, choice)
    last = subproblem_from_options([[(1, 0, -1.0, 0.0, 1.0)], [(1, 1, -1.0, 0.0, 1.0)], [(0, 9, 1.0, 0, 1)]])
    assert EnumerationSolver().solve(last).stats["chunks"] > 1


# --- the MILP's status mapping and failure paths --------------------------------------------------------


@pytest.mark.parametrize(
    ("status", "expected"),
    [
        (cp.OPTIMAL, SolveStatus.OPTIMAL),
        (cp.INFEASIBLE, SolveStatus.INFEASIBLE),
        (cp.INFEASIBLE_INACCURATE, SolveStatus.INFEASIBLE),
        (cp.OPTIMAL_INACCURATE, SolveStatus.ERROR),
        (cp.UNBOUNDED, SolveStatus.ERROR),
        (cp.USER_LIMIT, SolveStatus.ERROR),
        (cp.SOLVER_ERROR, SolveStatus.ERROR),
        (None, SolveStatus.ERROR),
    ],
)
def test_status_mapping(status: str | None, expected: SolveStatus) -> None:
    """cvxpy statuses map to the project's own; only a proven optimum counts as optimal."""
    assert map_status(status) is expected


def test_contradictory_fixes_are_infeasible() -> None:
    """Fixing two vehicles on one pickup makes HiGHS report infeasible, mapped to (-inf, None)."""
    problem = hand("O3")
    solver = CvxpyMilpSolver()
    form = formulate(problem, fixable=True)
    value, choice = solver.solve_with_fixes(problem, form, np.array([0, 1]))
    assert value == -np.inf and choice is None
    value, choice = solver.solve_with_fixes(problem, form, np.array([FREE, 1]))
    assert value == pytest.approx(MU * 96) and list(choice) == [-1, 1]
    with pytest.raises(ValueError, match="fixable=True"):
        solver.solve_with_fixes(problem, formulate(problem), np.array([0, -1]))
    with pytest.raises(ValueError, match="no pairs"):
        formulate(hand("no options"))


def test_solver_error_maps_to_error_status(monkeypatch: pytest.MonkeyPatch) -> None:
    """A cvxpy SolverError becomes status ERROR with an all-IDLE fallback choice and no value."""

    def fail(self: cp.Problem, *args: object, **kwargs: object) -> None:
        raise cp.SolverError("HiGHS crashed")

    monkeypatch.setattr(cp.Problem, "solve", fail)
    sol = CvxpyMilpSolver().solve(hand("O3"))
    assert sol.status is SolveStatus.ERROR
    assert list(sol.choice) == [-1, -1] and np.isnan(sol.value)
    assert "HiGHS crashed" in sol.stats["cvxpy_status"]


def test_failure_during_fix_and_resolve(monkeypatch: pytest.MonkeyPatch) -> None:
    """A re-solve that ends neither optimal nor infeasible turns the whole answer into ERROR."""
    calls = {"n": 0}
    real = milp.map_status

    def flaky(status: str | None) -> SolveStatus:
        calls["n"] += 1
        return real(status) if calls["n"] == 1 else SolveStatus.ERROR

    monkeypatch.setattr(milp, "map_status", flaky)
    # The optimum is the second option, so fix-and-resolve must re-solve with the first one fixed.
    problem = subproblem_from_options([[(1, 0, 1.0, 0.0, 1.0), (1, 1, 2.0, 0.0, 1.0)]])
    sol = CvxpyMilpSolver().solve(problem, lexmin=True)
    assert calls["n"] >= 2
    assert sol.status is SolveStatus.ERROR and np.isnan(sol.value)


def test_time_limit_is_validated_and_passed() -> None:
    """A bad time limit is refused; a generous one solves normally."""
    with pytest.raises(ValueError, match="time_limit must be > 0"):
        CvxpyMilpSolver(time_limit=0)
    with pytest.raises(ValueError, match="r1_earlier"):
        CvxpyMilpSolver(r1_earlier="dense")
    sol = CvxpyMilpSolver(time_limit=30.0).solve(hand("O3", "r1"))
    assert sol.status is SolveStatus.OPTIMAL and sol.value == pytest.approx(4.90)


def test_registry_holds_every_solver() -> None:
    """load_solvers returns the three solvers by name, each following the protocol."""
    assert {"enum", "milp", "fast"} <= set(SOLVERS)
    for name, factory in SOLVERS.items():
        solver = factory()
        assert solver.name == name and callable(solver.solve)
    assert isinstance(RewardMode("r1"), RewardMode)


def test_vehicle_without_idle() -> None:
    """A vehicle without IDLE needs a pair; fixing it IDLE is infeasible in every solver's fixes; its
    all-IDLE choice is not a value."""
    problem = hand("no IDLE R2")
    assert problem.options.tolist() == [2, 2] and problem.pair_count.tolist() == [2, 1]
    assert problem.joint_choices == 4 and not problem.all_idle_allowed
    with pytest.raises(ValueError, match="IDLE"):
        problem.value(np.array([-1, 2]))
    with pytest.raises(InputError, match="no pair"):
        subproblem_from_options([[]], idle=[False])
    with pytest.raises(InputError, match="one entry per vehicle"):
        subproblem_from_options([[(0, 1, 1.0, 0.0, 1.0)]], idle=[False, True])
    form = formulate(problem, fixable=True)
    value, choice = CvxpyMilpSolver().solve_with_fixes(problem, form, np.array([-1, FREE]))
    assert value == -np.inf and choice is None
    for mode in ("r2", "r1"):
        p = hand("no IDLE R2", mode)
        fixed = np.array([-1, FREE])
        assert assignment._r2_fixed(p, fixed, {"assignments": 0})[1] is None
        assert assignment._r1_fixed(p, fixed, {"assignments": 0})[1] is None
