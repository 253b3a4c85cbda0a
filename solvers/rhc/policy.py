"""The event-driven RHC dispatch policy of Chen & Cassandras (paper §IV; docs/formulation.md).

At every decision epoch the policy either runs the threshold rule (a batch of new requests only,
eq. 28) or the full solve: build the subproblem of Algorithm 1 (:mod:`rsopt.solvers.rhc.build`), solve it
exactly with a registered subproblem solver, and send every vehicle whose target changes a plan of
length 0 (IDLE) or 1, asking for a wake-up at ``t_k + H_k`` (A5).

Six methods are registered, two presets of parameters times three solvers: ``rhc``, ``rhc-enum``,
``rhc-milp`` run the chosen readings (:data:`~rsopt.solvers.rhc.params.CHOSEN`), ``rhc-paper``,
``rhc-paper-enum``, ``rhc-paper-milp`` the literal ones (:data:`~rsopt.solvers.rhc.params.PAPER`,
``RHCParams()``); ``-enum`` is the paper's enumeration, ``-milp`` cvxpy + HiGHS, the plain name the
exact assignment solver. Within a preset they differ only in the solver, so they take the same
decisions (the tests check it with ``lexmin``). Overrides apply on top of the preset.

Service guarantees (``setup.limits.active``; docs/formulation.md, "Service guarantees"). Every epoch,
full solve or threshold rule, tabulates the state with the passengers' deadlines
(:func:`~rsopt.solvers.rhc.context.make_context` with ``deadlines``), which does three things once for all
solvers: (1) a waiting passenger that no vehicle in service can reach by its pickup deadline even in the
best case (a vehicle with a free seat driving straight to it, a full one after its nearest drop-off) is
rejected in that decision (``Decision.reject``, reason "method") and leaves the tables; (2) a pickup is
a target of a vehicle only if the vehicle reaches the origin by the pickup deadline and could still
reach each of its riders straight from there by the rider's drop-off deadline, and a drop-off only if
every other rider could still be reached in time after it (unless no drop-off of the vehicle passes:
then all stay), so ``H_k``, ``S_j``, the threshold rule, ``B_l``, the ranks and ``T_{k,j}`` see only
those; (3) a simulated future route skips a pickup it would reach after the deadline, so such a
passenger adds nothing to ``F``. A new passenger's own drop-off cannot be planned before its pickup
(its destination is unknown until then, A17), so drop-offs can still be late. Without limits nothing of
this runs: decisions are those of the paper's model, bit for bit.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rsopt.core.errors import InputError, PolicyError
from rsopt.core.model import (
    IDLE,
    Decision,
    Event,
    EventKind,
    Objective,
    Plan,
    RunSetup,
    StateView,
    Stop,
    StopKind,
    round_time,
)
from rsopt.core.params import as_dict, configure
from rsopt.core.status import SolveStatus
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import FleetTable, make_context
from rsopt.solvers.rhc.horizon import wake_horizon
from rsopt.solvers.rhc.params import CHOSEN, LATER_READINGS, PAPER, RHCParams
from rsopt.solvers.rhc.threshold import threshold_rule
from rsopt.solvers.subproblem import Solution, SubproblemSolver

log = logging.getLogger(__name__)

#: The solver a failed solve falls back to: the exact assignment path, which takes the same decisions.
FALLBACK_SOLVER = "fast"

#: Method name of each solver name.
METHOD_NAMES = {"enum": "rhc-enum", "milp": "rhc-milp", "fast": "rhc"}


def _registered_solvers() -> dict[str, Callable[..., SubproblemSolver]]:
    # One seam for the tests, which replace the registry here to fake an uninstalled or failing solver.
    return dict(load_solvers())


class RHCPolicy:
    """Event-driven receding horizon control (Algorithm 1 with the threshold rule).

    Parameters
    ----------
    params
        Controller parameters; defaults to :class:`RHCParams` ().
    solver
        Name of a registered subproblem solver (``"enum"``, ``"milp"``, ``"fast"``) or a solver
        object implementing :class:`~rsopt.solvers.subproblem.SubproblemSolver`.
    name
        The method name the policy reports (default: from the solver, ``rhc``, ``rhc-enum``, ...).
    reference
        Build subproblems with the straightforward implementation instead of the fast path
        (:func:`~rsopt.solvers.rhc.reference.build_reference`); same decisions, slower. For the equivalence
        tests and ``benchmarks/bench_scale.py``; not a controller parameter, so not recorded.
    """

    def __init__(
        self,
        params: RHCParams | None = None,
        solver: str | SubproblemSolver = "fast",
        *,
        name: str | None = None,
        reference: bool = False,
    ) -> None:
        self.reference = bool(reference)
        self.params = RHCParams() if params is None else params
        if not isinstance(self.params, RHCParams):
            raise InputError(f"RHC params {params!r} is not an RHCParams")
        self.node_arrival_epochs = self.params.replan_on_zeta
        self._given: SubproblemSolver | None = None  # a solver object passed in, kept across runs
        if isinstance(solver, str):
            self._solver_name = solver
            self.name = METHOD_NAMES.get(solver, f"rhc-{solver}")
        else:
            if not callable(getattr(solver, "solve", None)):
                raise InputError(f"RHC solver {solver!r} has no solve method")
            self._given = solver
            self._solver_name = str(getattr(solver, "name", type(solver).__name__))
            self.name = f"rhc-{self._solver_name}"
        if name is not None:
            self.name = name
        self._solver: SubproblemSolver | None = self._given
        self._fallback: SubproblemSolver | None = None
        self._faults = 0
        self._objective: Objective | None = None
        self._deadlines = False  # the run's service limits are active (set by start)
        self._pending_wake = math.inf  # the κ last asked for (the simulator keeps only the latest)
        self._fleet = FleetTable()  # the fleet's rows from epoch to epoch (make_context's cache)

    def _table(self) -> FleetTable | None:
        """The fleet table :func:`make_context` updates in place; none in the reference mode (a fresh read)."""
        return None if self.reference else self._fleet

    @property
    def parameters(self) -> dict[str, Any]:
        """The controller's full settings (recorded with every run), but a later reading at its old value
        (:data:`~rsopt.solvers.rhc.params.LATER_READINGS`): then it is the controller of older records."""
        settings = {k: v for k, v in as_dict(self.params).items()
                    if not (k in LATER_READINGS and v == LATER_READINGS[k])}
        return {**settings, "solver": self._solver_name}

    # ------------------------------------------------------------------ Policy protocol
    def start(self, setup: RunSetup) -> None:
        """Read the run's objective, check ``D`` on its network, and build the solver."""
        self._objective = setup.objective
        self._deadlines = setup.limits.active
        self._pending_wake = math.inf
        self._faults = 0
        self._fleet = FleetTable()
        self.params.distance_scale(setup.network)
        self._solver = self._given if self._given is not None else self._make_solver()

    def _make_solver(self) -> SubproblemSolver:
        factories = _registered_solvers()
        factory = factories.get(self._solver_name)
        if factory is None:
            if self._solver_name in OPTIONAL_SOLVERS:  # registered only when its packages import
                return _Unavailable(self._solver_name, OPTIONAL_SOLVERS[self._solver_name])
            raise InputError(f"RHC solver {self._solver_name!r} unknown; known: {', '.join(sorted(factories))}")
        if self._solver_name == "enum":
            return factory(limit=self.params.enum_limit)
        return factory()

    def _solve(self, sp: Any, t: float) -> tuple[Solution | None, dict[str, Any]]:
        """Solve ``sp``; on a solver fault, log it and solve with :data:`FALLBACK_SOLVER` instead.

        Returns the solution (``None`` when the fallback failed too: keep the current targets) and the
        stats that record a fault (``fallback``: ``fast`` or ``keep``, and the ``fault``).
        """
        assert self._solver is not None
        try:
            sol = self._solver.solve(sp, lexmin=self.params.lexmin)
            if sol.status is SolveStatus.OPTIMAL:
                return sol, {}
            native = sol.stats.get("cvxpy_status") if isinstance(sol.stats, dict) else None
            fault = f"solver {self._solver_name!r} returned {sol.status.value}" + (f" ({native})" if native else "")
        except InputError:  # a refusal the user asked for (rhc-enum over enum_limit): not a fault
            raise
        except Exception as exc:  # noqa: BLE001 - a solver crash must not end the run: it is counted
            fault = f"solver {self._solver_name!r} failed ({type(exc).__name__}: {_first_line(exc)})"
        if self._solver_name != FALLBACK_SOLVER or self._given is not None:
            try:
                if self._fallback is None:
                    self._fallback = _registered_solvers()[FALLBACK_SOLVER]()
                sol = self._fallback.solve(sp, lexmin=self.params.lexmin)
                if sol.status is SolveStatus.OPTIMAL:
                    self._log_fault("%s at t=%g: %s; decided with the %r solver instead", self.name, t, fault,
                                    FALLBACK_SOLVER)
                    return sol, {"fallback": FALLBACK_SOLVER, "fault": fault}
            except InputError:
                raise
            except Exception as exc:  # noqa: BLE001 - see above
                fault += f"; {FALLBACK_SOLVER!r} failed too ({type(exc).__name__}: {_first_line(exc)})"
        self._log_fault("%s at t=%g: %s; every vehicle keeps its current target", self.name, t, fault)
        return None, {"fallback": "keep", "fault": fault}

    def _log_fault(self, message: str, *args: Any) -> None:
        # The first fault of a run is a warning; the others are counted in the run summary and logged
        # at INFO, so that a solver that always fails does not flood stderr.
        self._faults += 1
        log.log(logging.WARNING if self._faults == 1 else logging.INFO, message, *args)

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        """Threshold rule for a batch of requests only (while a κ is pending); else the full solve."""
        if self._objective is None:
            raise PolicyError(f"policy {self.name!r}: decide() called before start()")
        if events and all(e.kind is EventKind.REQUEST for e in events):
            if state.time < self._pending_wake < math.inf:
                return self._threshold(state, [e.passenger for e in events])
            # No κ is pending: the last full solve found nothing to serve (H = ∞) and the fleet is
            # idle. The threshold rule alone could leave a far request waiting for an event that
            # never comes, so these requests open a new RHC iteration instead (docs/formulation.md).
            return self._full(state, self._objective, trigger="request-idle")
        return self._full(state, self._objective, trigger="event")

    # ------------------------------------------------------------------ the two kinds of epoch
    def _threshold(self, state: StateView, passengers: list[int]) -> Decision:
        assert self._objective is not None
        t0 = time.perf_counter()
        ctx = make_context(state, self.params, self._objective, deadlines=self._deadlines, cache=self._table())
        steps, changed = threshold_rule(ctx, passengers, self.params.theta)
        controls: dict[int, Plan] = {j: (stop,) for j, stop in changed.items()}
        deltas = [s.delta for s in steps if s.vehicle >= 0]
        stats = {
            "new_passengers": len(steps),
            "switches": sum(s.switched for s in steps),
            "delta_max": max(deltas) if deltas else math.nan,
            "deltas": ";".join(f"{s.passenger}:{s.vehicle}:{s.delta:+.4f}" for s in steps),
            "build_s": time.perf_counter() - t0,
        }
        if self._deadlines:
            stats["rejected"] = len(ctx.rejected)
        return Decision(controls, wake_at=None, kind="threshold", stats=stats, reject=ctx.rejected)

    def _full(self, state: StateView, objective: Objective, *, trigger: str) -> Decision:
        assert self._solver is not None
        t0 = time.perf_counter()
        ctx = make_context(state, self.params, objective, deadlines=self._deadlines, cache=self._table())
        sp, info = build_subproblem(state, self.params, objective, ctx=ctx, reference=self.reference)
        t1 = time.perf_counter()
        sol, fault = self._solve(sp, state.time)
        t2 = time.perf_counter()
        reject = info.context.rejected
        limits = {"rejected": len(reject)} if self._deadlines else {}
        if sol is None:
            # Keep every current target and come back at the horizon, as after any full solve.
            self._pending_wake = wake_time(state.time, info.H)
            stats = dict(sp.describe()) | fault | {"H_k": info.H, "build_s": t1 - t0, "solve_s": t2 - t1,
                                                   "solver": self._solver_name, "trigger": trigger} | limits
            return Decision({}, wake_at=self._pending_wake, kind="full", stats=stats, reject=reject)
        controls: dict[int, Plan] = {}
        choice = np.asarray(sol.choice)
        moving = choice >= 0
        c = np.maximum(choice, 0)
        kinds = np.where(moving, sp.pair_kind[c] if sp.n_pairs else -1, -1).tolist()
        pids = np.where(moving, sp.pair_passenger[c] if sp.n_pairs else -1, -1).tolist()
        for j, kind, i in zip(sp.vehicles.tolist(), kinds, pids, strict=True):
            current = state.vehicles[j].plan
            if kind < 0:
                if current:
                    controls[j] = IDLE
            elif len(current) != 1 or current[0] != (kind, i):  # a Stop is a (kind, passenger) tuple
                controls[j] = (Stop(StopKind(kind), i),)
        # Wake at the horizon of the vehicles that move (docs/formulation.md, departure 8): an idle
        # vehicle next to a target would otherwise re-wake the controller every H_k, for nothing.
        wake_h = info.H if moving.all() else wake_horizon(info.context, moving)
        stats = dict(sp.describe())
        stats.update(
            {
                "H_k": info.H,
                "H_wake": wake_h,
                "objective": float(sol.value),
                "changes": len(controls),
                "build_s": t1 - t0,
                "solve_s": t2 - t1,
                "solver": self._solver_name,
                "trigger": trigger,
            }
        )
        stats.update(fault)
        stats.update(limits)
        self._pending_wake = wake_time(state.time, wake_h)
        return Decision(controls, wake_at=self._pending_wake, kind="full", stats=stats, reject=reject)


#: Solvers whose packages are optional, and the packages.
OPTIONAL_SOLVERS = {"milp": "cvxpy and highspy"}


class _Unavailable:
    """Stands in for a solver whose packages are not installed: every solve is a fault (and falls back)."""

    def __init__(self, name: str, packages: str) -> None:
        self.name, self.packages = name, packages

    def solve(self, problem: Any, *, lexmin: bool = False) -> Solution:
        raise ImportError(f"the {self.name} solver needs {self.packages}, not installed")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:200] if text else ""


def wake_time(t: float, H: float) -> float:
    """``t + H`` on the simulator's 1e-6 s grid, never at ``t`` itself; ``inf`` when ``H`` is."""
    if not math.isfinite(H):
        return math.inf
    w = round_time(t + H)
    # A horizon under the 1e-6 s grid would wake at t itself, which the simulator refuses.
    return w if w > t else round_time(t) + 1e-6


def _make(method: str, base: RHCParams, solver: str, overrides: dict[str, Any]) -> RHCPolicy:
    return RHCPolicy(configure(RHCParams, overrides, method=method, base=base), solver=solver, name=method)


def make_rhc(**overrides: Any) -> RHCPolicy:
    """``rhc``: the chosen readings (:data:`~rsopt.solvers.rhc.params.CHOSEN`), exact assignment solver."""
    return _make("rhc", CHOSEN, "fast", overrides)


def make_rhc_enum(**overrides: Any) -> RHCPolicy:
    """``rhc-enum``: the chosen readings, the paper's exhaustive enumeration."""
    return _make("rhc-enum", CHOSEN, "enum", overrides)


def make_rhc_milp(**overrides: Any) -> RHCPolicy:
    """``rhc-milp``: the chosen readings, the MILP (cvxpy + HiGHS)."""
    return _make("rhc-milp", CHOSEN, "milp", overrides)


def make_rhc_paper(**overrides: Any) -> RHCPolicy:
    """``rhc-paper``: the literal readings (:data:`~rsopt.solvers.rhc.params.PAPER`), assignment solver."""
    return _make("rhc-paper", PAPER, "fast", overrides)


def make_rhc_paper_enum(**overrides: Any) -> RHCPolicy:
    """``rhc-paper-enum``: the literal readings, the paper's exhaustive enumeration."""
    return _make("rhc-paper-enum", PAPER, "enum", overrides)


def make_rhc_paper_milp(**overrides: Any) -> RHCPolicy:
    """``rhc-paper-milp``: the literal readings, the MILP (cvxpy + HiGHS)."""
    return _make("rhc-paper-milp", PAPER, "milp", overrides)
