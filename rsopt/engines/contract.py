"""The decision contract every engine enforces, and the end-of-run bookkeeping every engine shares.

A policy answers an epoch with a :class:`~rsopt.core.model.Decision`; before an engine carries it out,
:func:`validate_decision` checks it against the very :class:`~rsopt.core.model.StateView` the policy
was given. Both engines call it, so a control that one engine refuses the other refuses too, with the
same message (``tests/engines/test_contract.py`` runs the same cases through both).

The rules:

- a control names a vehicle in service (in ``state.vehicles``);
- a plan is a sequence of distinct :class:`~rsopt.core.model.Stop` of existing passengers;
- ``pick i`` only of a waiting passenger, never by a leaving vehicle, never beyond the capacity
  (counted along the plan from the vehicle's load);
- ``drop i`` only of a passenger on board, or picked earlier in the same plan when destinations are
  known at request time;
- no passenger is picked in the plans of two vehicles (new plans and the plans kept);
- a rejection (``Decision.reject``) names a waiting passenger, once, and no new plan picks a passenger
  rejected now; a passenger no longer waiting (delivered, rejected before, expired at its pickup
  deadline) is named as such in the message;
- a wake-up lies after now (``math.inf`` cancels one, ``None`` keeps the one asked for).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from rsopt.core.errors import PolicyError, RunStopped
from rsopt.core.model import Decision, Plan, Requests, StateView, Stop, StopKind
from rsopt.core.records import DECISION_COLUMNS, EndKind, EndReason, StopRule


@dataclass(frozen=True)
class Checked:
    """A decision that passed the contract: the new plans by vehicle, and what it asks of the wake-up."""

    plans: Mapping[int, Plan]
    #: ``None``: keep the wake-up asked for before; ``math.inf``: cancel it; else the time of the new one.
    wake_at: float | None
    #: The waiting passengers the method rejects now, ascending.
    reject: tuple[int, ...] = ()


def validate_decision(
    state: StateView, decision: Decision, *, policy: str, n_passengers: int, dest_known: bool = False,
    describe: Callable[[int], str] | None = None,
) -> Checked:
    """Check ``decision`` against ``state`` (the rules in the module docstring); :class:`PolicyError` if not.

    ``describe`` says what became of a passenger who is not in the view (the ledger's words), for the
    message of a control that names one.
    """
    new: dict[int, Plan] = {}
    for j, plan in decision.controls.items():
        if isinstance(j, bool) or not isinstance(j, (int, np.integer)) or int(j) not in state.vehicles:
            raise PolicyError(f"policy {policy!r}: control for vehicle {j!r}, which is not in service")
        new[int(j)] = tuple(plan)
    rejected = _check_rejections(policy, state, decision, n_passengers, describe)
    for j, plan in new.items():
        _check_plan(policy, state, j, plan, n_passengers, dest_known, describe)
    holder: dict[int, int] = {}
    for j, v in state.vehicles.items():
        for s in new.get(j, v.plan):
            if s.kind is StopKind.PICK and s.passenger in rejected:
                if j in new:
                    raise PolicyError(f"policy {policy!r}: vehicle {j}: pick {s.passenger}, whom it rejects now")
                continue  # a kept plan's pick of a passenger rejected now: the engine removes the stop
            if s.kind is StopKind.PICK:
                if s.passenger in holder:
                    raise PolicyError(f"policy {policy!r}: vehicles {holder[s.passenger]} and {j} "
                                      f"both plan pick {s.passenger}")
                holder[s.passenger] = j
    wake = decision.wake_at
    if wake is not None and math.isfinite(wake) and not wake > state.time:
        raise PolicyError(f"policy {policy!r}: wake-up at {wake} is not after now ({state.time})")
    return Checked(new, None if wake is None else float(wake), tuple(sorted(rejected)))


def _check_rejections(policy: str, state: StateView, decision: Decision, n_passengers: int,
                      describe: Callable[[int], str] | None) -> set[int]:
    out: set[int] = set()
    for i in decision.reject:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= int(i) < n_passengers:
            raise PolicyError(f"policy {policy!r}: rejects passenger {i!r}, who does not exist")
        if int(i) in out:
            raise PolicyError(f"policy {policy!r}: rejects passenger {i} twice")
        if int(i) not in state.waiting:
            raise PolicyError(f"policy {policy!r}: rejects passenger {i}, who is not waiting"
                              + _why(int(i), describe))
        out.add(int(i))
    return out


def _why(i: int, describe: Callable[[int], str] | None) -> str:
    return f" ({describe(i)})" if describe is not None else ""


def _check_plan(policy: str, state: StateView, j: int, plan: Plan, n_passengers: int, dest_known: bool,
                describe: Callable[[int], str] | None = None) -> None:
    v = state.vehicles[j]
    load = v.load
    seen: set[Stop] = set()
    picked: set[int] = set()
    for s in plan:
        if not isinstance(s, Stop) or not isinstance(s.kind, StopKind):
            raise PolicyError(f"policy {policy!r}: vehicle {j}: {s!r} is not a Stop")
        i = s.passenger
        if s in seen:
            raise PolicyError(f"policy {policy!r}: vehicle {j}: {s.kind.name.lower()} {i} twice in its plan")
        seen.add(s)
        if not (0 <= i < n_passengers):
            raise PolicyError(f"policy {policy!r}: vehicle {j}: passenger {i} does not exist")
        if s.kind is StopKind.PICK:
            if i not in state.waiting:
                raise PolicyError(f"policy {policy!r}: vehicle {j}: pick {i}, who is not waiting" + _why(i, describe))
            if state.time > state.waiting[i].pickup_deadline:
                raise PolicyError(f"policy {policy!r}: vehicle {j}: pick {i}, whose pickup deadline "
                                  f"{state.waiting[i].pickup_deadline:g} s has passed")
            if v.leaving:
                raise PolicyError(f"policy {policy!r}: vehicle {j} is leaving and cannot pick {i}")
            load += 1
            picked.add(i)
            if load > v.capacity:
                raise PolicyError(f"policy {policy!r}: vehicle {j}: pick {i} exceeds capacity {v.capacity}")
        elif i in v.onboard or (i in picked and dest_known):
            load -= 1
        else:
            raise PolicyError(f"policy {policy!r}: vehicle {j}: drop {i}, who is not on board")


# ---------------------------------------------------------------------------------------- the decision log
def decision_row(epoch: int, t: float, decision: Decision, n_events: int, wall_s: float) -> dict[str, Any]:
    """One row of the decision log: the epoch, its time and kind, the batch size, the wall time, the stats."""
    row: dict[str, Any] = {"epoch": epoch, "time": t, "kind": decision.kind, "n_events": n_events, "wall_s": wall_s}
    row.update(decision.stats)
    return row


def decision_table(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    """The decision log as a table; an empty log still has the standard columns."""
    table = pd.DataFrame(list(rows))
    return pd.DataFrame(columns=DECISION_COLUMNS) if table.empty else table


# ---------------------------------------------------------------------------------------- the end of a run
def run_loop(loop: Callable[[], EndReason], clock: Callable[[], float]) -> tuple[EndReason, list[str]]:
    """Run an engine's step loop; Ctrl-C and :class:`RunStopped` end it as a partial run, with its note.

    ``clock`` gives the simulated time reached, for the note.
    """
    try:
        return loop(), []
    except KeyboardInterrupt:  # keep what was simulated: the caller writes a partial run
        return (EndReason(EndKind.INTERRUPTED),
                [f"interrupted by the user at t={clock():g} s: a partial run"])
    except RunStopped as stop:
        return (EndReason(EndKind.STOPPED, cause=stop.reason),
                [f"stopped at t={clock():g} s ({stop.reason}): a partial run"])


def short_note(stop: StopRule, measured: int, reason: EndReason) -> list[str]:
    """The note of a run that ended before its delivery target, if it did."""
    if stop.deliveries is not None and measured < stop.deliveries:
        return [f"stopped short: {measured} of {stop.deliveries} measured deliveries ({reason})"]
    return []


class Tally:
    """The measured deliveries of a run as they happen, and the stop rule's test: one rule for both engines.

    Under a delivery target, drop-offs at or after the warm-up count, in order; under a cohort rule
    (:attr:`StopRule.window`), drop-offs of cohort passengers; under an end time, none (the sample is
    taken at the end, :func:`measured_by_time`).
    """

    def __init__(self, stop: StopRule, requests: Requests) -> None:
        self.stop = stop
        self.cohort: tuple[int, ...] = stop.cohort(requests.time) if stop.cohort_rule else ()
        self._members = frozenset(self.cohort)
        self.delivered: list[int] = []
        #: Cohort passengers rejected (service guarantees): their fate is known, as a delivery's is.
        self.rejected_members = 0

    def rejected(self, i: int) -> None:
        """Passenger ``i`` was rejected: a cohort passenger's ending, as a drop-off is."""
        if self.stop.cohort_rule and i in self._members:
            self.rejected_members += 1

    def dropoff(self, i: int, t: float) -> None:
        """Passenger ``i`` was delivered at ``t``."""
        if self.stop.cohort_rule:
            if i in self._members:
                self.delivered.append(i)
        elif self.stop.deliveries is not None and t >= self.stop.warmup:
            self.delivered.append(i)

    @property
    def target(self) -> int | None:
        """The measured deliveries that end the run: the delivery target, the cohort's size, or none."""
        return len(self.cohort) if self.stop.cohort_rule else self.stop.deliveries

    def reached(self) -> bool:
        """The stop rule's target is reached: the run ends now."""
        target = self.target
        return target is not None and len(self.delivered) + self.rejected_members >= target

    def reason(self) -> EndReason:
        """Why a run that reached its target ended."""
        if self.stop.cohort_rule:
            return EndReason(EndKind.COHORT_SERVED, count=len(self.cohort), rejected=self.rejected_members)
        return EndReason(EndKind.DELIVERIES, count=self.stop.deliveries)

    def no_more_events(self, n_requests: int) -> EndReason:
        """Why a run ended when nothing more could happen (with the count reached of a target)."""
        if n_requests and self.target is not None:
            return EndReason(EndKind.NO_MORE_EVENTS, count=len(self.delivered), target=self.target)
        return EndReason(EndKind.NO_MORE_EVENTS)

    def measured(self, sigma: np.ndarray) -> tuple[int, ...]:
        """The measured passengers at the end (``sigma``: drop-off times by id, NaN if not delivered)."""
        if self.stop.cohort_rule:
            return self.cohort
        if self.stop.deliveries is not None:
            return tuple(int(i) for i in self.delivered[: self.stop.deliveries])
        return tuple(measured_by_time(sigma, self.stop.warmup))

    def notes(self) -> list[str]:
        """The note of a cohort not all delivered, or empty; :func:`short_note` covers a delivery target."""
        if not self.stop.cohort_rule:
            return []
        if not self.cohort:
            return ["the cohort is empty: no request in the window "
                    f"[{self.stop.warmup:g}, {self.stop.window_end:g}) s"]
        left = len(self.cohort) - len(self.delivered) - self.rejected_members
        if left > 0:
            return [f"{left} of {len(self.cohort)} cohort passengers not delivered by the end: their times are "
                    "censored at the end (the cohort figures are lower bounds)"]
        return []


def measured_by_time(sigma: np.ndarray, warmup: float) -> list[int]:
    """Passengers delivered at or after the warm-up, in delivery order (ties by id): an end-time rule's sample."""
    out = [int(i) for i in np.flatnonzero(np.isfinite(sigma)) if sigma[i] >= warmup]
    out.sort(key=lambda i: (sigma[i], i))
    return out


__all__ = ["Checked", "Tally", "decision_row", "decision_table", "measured_by_time", "run_loop", "short_note",
           "validate_decision"]
