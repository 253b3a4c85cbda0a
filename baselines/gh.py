"""The paper's greedy insertion heuristic GH (Section V, A37; docs/formulation.md, "The baselines").

Each vehicle executes a stop sequence. A new request ``i`` (α) is inserted as ``pick i`` at the
cheapest position of every vehicle's sequence, the cost being the increase of ``J_j`` (weighted
waiting and travel of everyone in the sequence, ``i`` included) under capacity at every stop; the
cheapest vehicle gets it (ties: lowest vehicle id, then lowest position) and the assignment is never
revised. At a pickup (π) the now known destination is inserted as ``drop i`` the same way into the
vehicle's remaining sequence. Requests that fit no vehicle wait in a FIFO queue and are retried when
capacity may have freed up.

The sequences are always rebuilt from the plans in the state view: the simulator removes stops as
they are executed (pass-by drop-offs included, A32), so a private copy could drift. The only private
state is the queue.

Service guarantees (``setup.limits.active``): a position is feasible only if, on the vehicle's
predicted schedule after the insertion (its speed on the planning network, as above), every pick of
the sequence is at or before that passenger's pickup deadline and every drop at or before its
drop-off deadline (a stop the current sequence already reaches late may only not be delayed further,
:func:`rsopt.baselines.insertion.insertion_deadlines`). A request that no vehicle can take so is rejected
at once (``Decision.reject``), as in Alonso-Mora et al. and FleetPy; so nothing is queued and
``retry_on`` has no effect. The drop-off deadlines checked depend on what is known at the request:

- destination known (``dest_known_at_request``): ``pick i`` goes, as without limits, at the
  cheapest position, but only at one from which ``drop i`` can still be inserted on time, and the
  drop is inserted with it (cheapest on-time position after the pick), so every later insertion
  keeps that deadline too; under the free travel model no drop-off is then late;
- destination unknown (the default): only ``pick i`` can be planned, so the deadlines checked at the
  request are those of the riders on board; the new passenger's own is checked when its drop is
  inserted at the pickup, at the cheapest position that keeps every stop on time and, if none does,
  at the one that keeps every pick on time with the least total drop-off lateness (the passenger is
  on board: it must be dropped somewhere). A drop-off can then be late even under free travel.

Under the free travel model the predicted schedule is the one driven, so no pickup is late; under
other travel models a pick may still miss its deadline, and the engine then rejects the passenger
(an EXPIRE event, which needs nothing of GH: the plans are rebuilt from the state view). Without
limits none of this runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rsopt.baselines.insertion import (
    changed_plans,
    cheapest_insertion,
    first_minimum,
    insert_missing_drops,
    insertion_deadlines,
    pick_and_drop,
    stop_table,
)
from rsopt.core.errors import InputError
from rsopt.core.model import Decision, Event, EventKind, Objective, Plan, RunSetup, StateView, Stop, StopKind
from rsopt.core.params import as_dict, configure
from rsopt.core.tolerance import tolerance

#: Pickup insertion costs of :class:`GreedyInsertionConfig`.
PICK_COSTS = ("system", "own_wait")


@dataclass(frozen=True)
class GreedyInsertionConfig:
    """Settings of GH.

    Attributes
    ----------
    retry_on
        Event kinds at which queued requests are retried. The paper names δ (a seat frees up); the
        default adds π (the inserted drop frees a seat later in the sequence) and β (a vehicle joins
        idle). ``(EventKind.DROPOFF,)`` is the paper's literal reading.
    """

    retry_on: tuple[EventKind, ...] = (EventKind.DROPOFF, EventKind.PICKUP, EventKind.JOIN)
    cost: str = "system"

    def __post_init__(self) -> None:
        if self.cost not in PICK_COSTS:
            raise InputError(f"gh: cost {self.cost!r} is not one of {', '.join(PICK_COSTS)}")
        kinds = []
        for k in self.retry_on:
            try:
                kinds.append(EventKind(k))
            except ValueError:
                raise InputError(f"gh: retry_on entry {k!r} is not an event kind") from None
        if EventKind.REQUEST in kinds:
            raise InputError("gh: retry_on must not contain REQUEST (a request is tried on arrival)")
        object.__setattr__(self, "retry_on", tuple(sorted(set(kinds))))


@dataclass(frozen=True)
class PickChoice:
    """Where GH would put ``pick i``: vehicle, position in its plan, cost increase, new plan."""

    vehicle: int
    position: int
    delta: float
    plan: Plan
    evaluated: int


#: Relative slack on the lower bound before a vehicle is pruned: far above the rounding of a
#: sequence cost (a few ulps), so pruning never drops a vehicle that rounding could make a tie.
PRUNE_SLACK = 1e-6


def best_pick_insertion(
    state: StateView,
    plans: dict[int, Plan],
    passenger: int,
    objective: Objective,
    *,
    cost: str = "system",
    reference: bool = False,
    deadlines: bool = False,
) -> tuple[PickChoice | None, int]:
    """Cheapest insertion of ``pick passenger`` over all vehicles, and how many positions were tried.

    ``cost`` is ``"system"`` (increase of ``J_j``) or ``"own_wait"`` (the passenger's own weighted
    waiting), see :class:`GreedyInsertionConfig`. Vehicles that are leaving take no new requests.
    Ties: lowest vehicle id, then lowest position.

    Unless ``reference``, vehicles are tried by a lower bound of their cost and skipped once the bound
    exceeds the best cost found: wherever ``pick i`` goes, the passenger is picked no earlier than
    ``t + d(x_j, o_i)/v_j`` (triangle inequality), and with either cost the increase is at least
    ``μ_w`` times that wait (the stops after it are only delayed); and a vehicle whose plan ends
    full has no feasible position at all. The count returned is that of
    the reference (every position of every vehicle that takes requests), so decision logs agree.

    With ``deadlines`` a position counts only if every stop of the new sequence is on time
    (:func:`rsopt.baselines.insertion.insertion_deadlines`); unless ``reference``, a vehicle that cannot reach
    the origin by the pickup deadline even directly is then skipped. If the destination is known then,
    the choice also carries ``drop passenger`` (:func:`rsopt.baselines.insertion.pick_and_drop`), so that
    its drop-off deadline is planned for and kept by later insertions.
    """
    if cost not in PICK_COSTS:
        raise InputError(f"gh: cost {cost!r} is not one of {', '.join(PICK_COSTS)}")
    pick = Stop.pick(passenger)
    p = state.passenger(passenger)
    pair = deadlines and p.destination is not None
    new = (pick, Stop.drop(passenger)) if pair else (pick,)
    found: list[PickChoice] = []
    evaluated = 0
    ids = [j for j in sorted(state.vehicles) if not state.vehicles[j].leaving]
    for j in ids:
        evaluated += len(plans[j]) + 1
    if not (reference or pair):
        # Wherever pick i goes, the load at the end of the plan rises by one: a vehicle already full
        # at its end has no feasible position, so its stop table need not be built.
        ids = [j for j in ids if _end_load(state, j, plans[j]) < state.vehicles[j].capacity]
    if reference or len(ids) < 2:
        order = ids
        bound = np.full(len(ids), -np.inf)
    else:
        pos = [state.vehicles[j].position for j in ids]
        d = state.network.distance_matrix(pos, [p.origin])[:, 0]
        speed = np.array([state.vehicles[j].speed for j in ids], dtype=np.float64)
        lb = objective.mu_w * (float(state.time) + d / speed - float(p.request_time))
        rank = np.lexsort((np.arange(len(ids)), lb))  # by bound, then id
        if deadlines:  # the earliest pickup, with the same slack as the cost bound
            earliest = float(state.time) + d / speed
            dl = p.pickup_deadline
            rank = rank[earliest[rank] - PRUNE_SLACK * np.maximum(1.0, earliest[rank]) <= dl]
        order = [ids[int(r)] for r in rank]
        bound = lb[rank]
    best = np.inf
    for j, lb_j in zip(order, bound.tolist(), strict=True):
        if lb_j - PRUNE_SLACK * max(1.0, abs(lb_j)) > best + tolerance(best if np.isfinite(best) else 0.0):
            break  # this and every later vehicle costs more than the best found
        plan = plans[j]
        table = stop_table(state, j, (*plan, *new), objective)
        base = np.arange(len(plan))
        own = cost == "own_wait"
        if pair:
            ins = pick_and_drop(table, base, insertion_deadlines(state, table, base), own=own)
        else:
            deadline = insertion_deadlines(state, table, base) if deadlines else None
            ins = cheapest_insertion(table, base, len(plan), own=own, deadline=deadline)
        if ins is not None:
            found.append(PickChoice(j, ins.position, ins.delta, table.plan(ins.sequence), ins.evaluated))
            best = min(best, ins.delta)
    if not found:
        return None, evaluated
    found.sort(key=lambda c: c.vehicle)  # the tie rule goes by vehicle id
    k = first_minimum(np.array([c.delta for c in found]))
    return found[k], evaluated


def _end_load(state: StateView, vehicle: int, plan: Plan) -> int:
    """The vehicle's load after the last stop of ``plan`` (a pick +1, a drop −1)."""
    picks = sum(1 for st in plan if st.kind is StopKind.PICK)
    return int(state.vehicles[vehicle].load) + picks - (len(plan) - picks)


class GreedyInsertionPolicy:
    """GH as a dispatch policy (method names ``gh`` and ``gh-paper``).

    Parameters
    ----------
    config
        Settings; the defaults follow docs/formulation.md ("The baselines") with the retry events noted in
        :class:`GreedyInsertionConfig`.
    name
        The method name the policy reports.
    reference
        Try every vehicle for every pickup (no lower-bound pruning); same decisions, slower. For the
        equivalence tests and ``benchmarks/bench_scale.py``; not a setting, so not recorded.
    """

    node_arrival_epochs = False

    def __init__(
        self, config: GreedyInsertionConfig | None = None, *, name: str = "gh", reference: bool = False
    ) -> None:
        self.config = config if config is not None else GreedyInsertionConfig()
        self.reference = bool(reference)
        self.name = name
        self._objective: Objective | None = None
        self._limits = False
        self._queue: list[int] = []

    @property
    def parameters(self) -> dict[str, Any]:
        """The settings (recorded with every run)."""
        return as_dict(self.config)

    @property
    def queue(self) -> tuple[int, ...]:
        """Requests waiting for a vehicle with room, first come first."""
        return tuple(self._queue)

    def start(self, setup: RunSetup) -> None:
        self._objective = setup.objective
        self._limits = setup.limits.active
        self._queue = []

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        if self._objective is None:
            raise InputError("gh: decide() called before start()")
        obj = self._objective
        plans = {j: v.plan for j, v in state.vehicles.items()}
        if self._limits:  # the engine removes the pick of a passenger who left unserved, not a drop planned with it
            known = state.waiting.keys() | state.onboard.keys()
            plans = {j: tuple(s for s in plan if s.passenger in known) if plan else plan for j, plan in plans.items()}
        picks = retried = queued = 0

        # π: the destination is now known; insert the drop into the remaining sequence.
        drops, evaluated = insert_missing_drops(state, plans, obj, deadlines=self._limits)

        # The queue holds only requests still waiting; earlier ones are retried first (FIFO).
        self._queue = [i for i in self._queue if i in state.waiting]
        kinds = {e.kind for e in events}
        if self._queue and kinds.intersection(self.config.retry_on):
            still: list[int] = []
            for i in self._queue:  # empty under service guarantees: nothing is queued then
                choice, n = best_pick_insertion(state, plans, i, obj, cost=self.config.cost, reference=self.reference)
                evaluated += n
                retried += 1
                if choice is None:
                    still.append(i)
                else:
                    plans[choice.vehicle] = choice.plan
                    picks += 1
            self._queue = still

        new = sorted({e.passenger for e in events if e.kind is EventKind.REQUEST})
        rejected: list[int] = []
        for i in new:
            if i not in state.waiting or i in self._queue:
                continue
            choice, n = best_pick_insertion(state, plans, i, obj, cost=self.config.cost, reference=self.reference,
                                            deadlines=self._limits)
            evaluated += n
            if choice is None and self._limits:
                rejected.append(i)  # no vehicle can serve it within its limits: rejected at once
            elif choice is None:
                self._queue.append(i)
                queued += 1
            else:
                plans[choice.vehicle] = choice.plan
                picks += 1

        if not (new or retried or drops):
            return None
        controls = changed_plans(state, plans)
        kind = "insert-pick" if new else ("retry" if retried else "insert-drop")
        stats = {
            "candidates": evaluated,
            "picks_inserted": picks,
            "drops_inserted": drops,
            "retried": retried,
            "queued": queued,
            "queue": len(self._queue),
        }
        if self._limits:
            stats["rejected"] = len(rejected)
        return Decision(controls=controls, kind=kind, stats=stats, reject=tuple(rejected))


def make_gh(**overrides: Any) -> GreedyInsertionPolicy:
    """``gh``: GH with :class:`GreedyInsertionConfig` defaults changed by ``overrides``."""
    return GreedyInsertionPolicy(configure(GreedyInsertionConfig, overrides, method="gh"))


#: The preset of ``gh-paper``: the paper's §V read literally (the new passenger's own waiting only).
PAPER = GreedyInsertionConfig(cost="own_wait")


def make_gh_paper(**overrides: Any) -> GreedyInsertionPolicy:
    """``gh-paper``: GH costing a pickup by the new passenger's own waiting only; ``overrides`` on top."""
    return GreedyInsertionPolicy(configure(GreedyInsertionConfig, overrides, method="gh-paper", base=PAPER),
                                 name="gh-paper")
