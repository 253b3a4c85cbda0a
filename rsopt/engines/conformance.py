"""Conformance cases of the decision contract: one bad decision each, refused alike by every engine.

Each :class:`Case` is a small :class:`Scenario` (a 4x4 grid, one or two vehicles, two requests, a
300 s end time) and a *bad policy*: it serves the passengers one at a time and, at the first epoch at
which a condition of the state holds, issues one decision that breaks one rule of
:func:`rsopt.engines.contract.validate_decision`. The case names the :class:`PolicyError` message the
engine must raise. Every bad decision is triggered by the state, never by an epoch number or a time
the engine chooses, because engines observe events differently (the sumo engine at the end of each
step, in its own order); and the messages name only vehicles, passengers and times that every engine
sees alike, so one engine's message is the other's (``tests/engines/test_contract.py``).

The scenarios are instance-like (:class:`~rsopt.core.instances.InstanceLike`, with ``sumo_net=None``:
the sumo engine generates its network), so any engine of the registry runs them
(:func:`run_scenario`), with a bad policy or any other; ``rsopt check-method`` runs every method
through them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from rsopt.core.errors import PolicyError
from rsopt.core.model import (
    NO_LIMITS,
    Decision,
    Event,
    EventKind,
    Fleet,
    Objective,
    Plan,
    Policy,
    Requests,
    RunSetup,
    ServiceLimits,
    StateView,
    Stop,
    StopKind,
)
from rsopt.core.network import Point, RoadNetwork, grid_network
from rsopt.core.records import Monitor, RunResult, StopRule
from rsopt.engines.base import RunOptions, load_engine

#: The nominal speed of the scenarios' vehicles (m/s).
SPEED_MPS = 10.0
#: When the scenarios end; every bad decision comes well before.
END_S = 300.0
#: The leave time of the leaving scenario's vehicle: its first rider is on board then, the second
#: request comes after it.
LEAVE_S = 40.0
#: The wake-up the bad policy of ``wake-up-not-after-now`` asks for first: a time both engines reach
#: exactly (the sumo engine's 1 s steps land on it).
WAKE_S = 30.0


# ------------------------------------------------------------------------------------ the scenarios
@cache
def conformance_grid() -> RoadNetwork:
    """The 4x4 two-way grid of the scenarios, 150 m blocks (junction ``u`` at row ``u // 4``, column ``u % 4``)."""
    return grid_network(4, 4, 150.0, name="conformance-4x4")


def _at(edge: str, offset: float) -> Point:
    net = conformance_grid()
    return net.edge_point(net.edge_index(edge), offset)


@dataclass(eq=False)
class Scenario:
    """A fixed small setting, instance-like: network, fleet, requests and stop rule, nothing seeded.

    Not frozen only because :class:`~rsopt.core.instances.InstanceLike` declares plain (settable)
    attributes; nothing changes a scenario after it is made.
    """

    name: str
    network: RoadNetwork
    fleet: Fleet
    requests: Requests
    stop: StopRule
    sumo_net: Path | None = None  # the sumo engine generates a network from ``network``
    # What InstanceLike asks of an instance, from the above.
    rate_per_min: float = field(init=False)
    warmup_s: float = field(init=False)
    deliveries: int | None = field(init=False)
    end_time_s: float | None = field(init=False)

    def __post_init__(self) -> None:
        span = float(self.requests.time[-1]) if len(self.requests) else 0.0
        self.rate_per_min = 60.0 * len(self.requests) / span if span > 0 else 1.0
        self.warmup_s, self.deliveries, self.end_time_s = self.stop.warmup, self.stop.deliveries, self.stop.end_time

    def make_fleet(self, seed: int, vehicles: int | None = None, capacity: int | None = None) -> Fleet:
        """The scenario's fleet (the seed changes nothing; ``vehicles`` keeps the first ones)."""
        fleet = self.fleet
        n = len(fleet) if vehicles is None else vehicles
        cap = fleet.capacity[:n] if capacity is None else np.full(n, capacity)
        return Fleet(cap, fleet.speed[:n], fleet.start[:n],
                     None if fleet.join_time is None else fleet.join_time[:n],
                     None if fleet.leave_time is None else fleet.leave_time[:n])

    def make_requests(self, seed: int, rate_per_min: float | None = None, until_s: float | None = None) -> Requests:
        """The scenario's requests (fixed: the seed and the rate change nothing)."""
        return self.requests

    def summary(self) -> dict[str, Any]:
        return {"name": self.name, "vehicles": len(self.fleet), "requests": len(self.requests),
                "end_time_s": self.stop.end_time}


def _requests(second_at: float) -> Requests:
    """Passenger 0 at 5 s, a long ride from the top-left corner to the far side; passenger 1 later."""
    return Requests(np.array([5.0, second_at]), (_at("0to1", 90.0), _at("5to6", 75.0)),
                    (_at("14to15", 75.0), _at("9to10", 75.0)), source="conformance")


def one_vehicle(capacity: int = 2) -> Scenario:
    """One vehicle just behind passenger 0's origin; passenger 1 asks at 20 s, while 0 rides."""
    fleet = Fleet(np.array([capacity]), np.array([SPEED_MPS]), (_at("0to1", 30.0),))
    return Scenario(f"one-vehicle-cap{capacity}", conformance_grid(), fleet, _requests(20.0),
                    StopRule(end_time=END_S))


def leaving_vehicle() -> Scenario:
    """As :func:`one_vehicle`, but the vehicle is asked to leave at 40 s, with passenger 0 on board."""
    base = one_vehicle()
    fleet = replace(base.fleet, leave_time=np.array([LEAVE_S]))
    return Scenario("leaving-vehicle", base.network, fleet, _requests(LEAVE_S + 10.0), base.stop)


def two_vehicles() -> Scenario:
    """Two vehicles far from passenger 0 (the first still on its way when passenger 1 asks at 20 s)."""
    fleet = Fleet(np.array([2, 2]), np.full(2, SPEED_MPS), (_at("15to14", 75.0), _at("12to13", 75.0)))
    return Scenario("two-vehicles", conformance_grid(), fleet, _requests(20.0), StopRule(end_time=END_S))


@cache
def _grid_11() -> RoadNetwork:
    return grid_network(11, 11, 150.0, name="grid-11-like")


def grid_scenario(seed: int = 1, *, end_s: float = END_S, vehicles: int = 7, capacity: int = 4,
                  rate_per_min: float = 3.0) -> Scenario:
    """A grid-11-like setting, seeded: the 11x11 grid of 150 m blocks, Poisson requests until ``end_s``.

    Vehicles start and requests begin and end at points uniform over the edges (all of one length),
    trips at least 100 m long; no warm-up.
    """
    net = _grid_11()
    rng = np.random.default_rng([seed, 11])

    def point() -> Point:
        return net.edge_point(int(rng.integers(net.n_edges)), float(rng.uniform(1.0, 149.0)))

    starts = tuple(point() for _ in range(vehicles))
    times: list[float] = []
    origins: list[Point] = []
    dests: list[Point] = []
    t = float(rng.exponential(60.0 / rate_per_min))
    while t < end_s:
        o, r = point(), point()
        if net.distance(o, r) >= 100.0:
            times.append(t)
            origins.append(o)
            dests.append(r)
            t += float(rng.exponential(60.0 / rate_per_min))
    fleet = Fleet(np.full(vehicles, capacity), np.full(vehicles, SPEED_MPS), starts)
    requests = Requests(np.array(times), tuple(origins), tuple(dests), source=f"poisson {rate_per_min:g}/min")
    return Scenario(f"grid-11-like-seed{seed}", net, fleet, requests, StopRule(end_time=end_s))


def scenarios() -> list[Scenario]:
    """Every distinct scenario of :data:`CASES`, once each, in order."""
    return [one_vehicle(), one_vehicle(capacity=1), leaving_vehicle(), two_vehicles()]


# ------------------------------------------------------------------------------------ the bad policies
def serve(state: StateView) -> dict[int, Plan]:
    """A correct control: riders driven home one at a time, idle vehicles sent to the first waiting."""
    controls: dict[int, Plan] = {}
    taken = {s.passenger for v in state.vehicles.values() for s in v.plan}
    for j, v in state.vehicles.items():
        if v.plan:
            continue
        if v.onboard:
            controls[j] = (Stop.drop(v.onboard[0]),)
        elif not v.leaving:
            free = [i for i in state.waiting if i not in taken]
            if free:
                controls[j] = (Stop.pick(free[0]),)
                taken.add(free[0])
    return controls


#: A fault: the bad decision for this state and batch, or ``None`` while its condition does not hold.
Fault = Callable[[StateView, Sequence[Event]], Decision | None]


class FaultyPolicy:
    """Serves correctly until its fault's condition holds, then issues the fault's bad decision once."""

    node_arrival_epochs = False

    def __init__(self, name: str, fault: Fault, *, wake_at: float | None = None) -> None:
        self.name = name
        self.fault = fault
        self.wake_at = wake_at  # asked for at the first epoch (the wake-up case needs a κ to happen)
        self._first = True

    def start(self, setup: RunSetup) -> None:
        self._first = True

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        bad = self.fault(state, events)
        if bad is not None:
            return bad
        wake = self.wake_at if self._first else None
        self._first = False
        controls = serve(state)
        return Decision(controls, wake_at=wake, kind="serve") if controls or wake is not None else None


def _first_waiting(state: StateView, vehicle: int = 0) -> int | None:
    """The lowest waiting passenger, if any, while ``vehicle`` is in service."""
    return next(iter(state.waiting), None) if vehicle in state.vehicles else None


def _unknown_vehicle(state: StateView, events: Sequence[Event]) -> Decision | None:
    return Decision({7: ()})


def _full_vehicle(state: StateView, events: Sequence[Event]) -> Decision | None:
    free = [i for i in state.waiting if state.assigned_vehicle(i) < 0]
    for j, v in state.vehicles.items():
        if v.onboard and v.load >= v.capacity and free:
            return Decision({j: (Stop.pick(free[0]), Stop.drop(v.onboard[0]))})
    return None


def _pick_rider(state: StateView, events: Sequence[Event]) -> Decision | None:
    for j, v in state.vehicles.items():
        if v.onboard:
            return Decision({j: (Stop.pick(v.onboard[0]),)})
    return None


def _reject_rider(state: StateView, events: Sequence[Event]) -> Decision | None:
    for v in state.vehicles.values():
        if v.onboard:
            return Decision(reject=(v.onboard[0],))
    return None


def _reject_and_pick(state: StateView, events: Sequence[Event]) -> Decision | None:
    i = _first_waiting(state)
    return None if i is None else Decision({0: (Stop.pick(i),)}, reject=(i,))


def _pick_expired(state: StateView, events: Sequence[Event]) -> Decision | None:
    gone = [e.passenger for e in events if e.kind is EventKind.EXPIRE]
    return Decision({0: (Stop.pick(gone[0]),)}) if gone and 0 in state.vehicles else None


def _drop_waiting(state: StateView, events: Sequence[Event]) -> Decision | None:
    i = _first_waiting(state)
    return None if i is None else Decision({0: (Stop.drop(i),)})


def _pick_by_leaving(state: StateView, events: Sequence[Event]) -> Decision | None:
    for j, v in state.vehicles.items():
        if v.leaving and state.waiting:
            return Decision({j: (*(Stop.drop(r) for r in v.onboard), Stop.pick(next(iter(state.waiting))))})
    return None


def _duplicate_stop(state: StateView, events: Sequence[Event]) -> Decision | None:
    i = _first_waiting(state)
    return None if i is None else Decision({0: (Stop.pick(i), Stop.pick(i))})


def _picked_twice(state: StateView, events: Sequence[Event]) -> Decision | None:
    # A pick kept in one vehicle's plan, and a new plan of another vehicle picking the same passenger.
    for j, v in state.vehicles.items():
        picks = [s.passenger for s in v.plan if s.kind is StopKind.PICK]
        others = [k for k in state.vehicles if k != j]
        if picks and others:
            return Decision({others[0]: (Stop.pick(picks[0]),)})
    return None


def _wake_now(state: StateView, events: Sequence[Event]) -> Decision | None:
    if any(e.kind is EventKind.WAKE for e in events):
        return Decision(wake_at=state.time)
    return None


def _not_a_stop(state: StateView, events: Sequence[Event]) -> Decision | None:
    i = _first_waiting(state)
    # A bare tuple equal to Stop.pick(i): the mistake of building plans without the Stop type.
    return None if i is None else Decision({0: ((1, i),)})  # type: ignore[dict-item]


def _no_such_passenger(state: StateView, events: Sequence[Event]) -> Decision | None:
    return Decision({0: (Stop.pick(99),)}) if 0 in state.vehicles else None


@dataclass(frozen=True)
class Case:
    """One bad decision: the scenario it happens in, the policy that issues it, the message expected."""

    name: str
    scenario: Callable[[], Scenario]
    fault: Fault
    message: str
    #: The wake-up the bad policy asks for at its first epoch (``None``: none).
    wake_at: float | None = None
    #: The run's service guarantees (the cases of rejections).
    limits: ServiceLimits = NO_LIMITS

    @property
    def policy_name(self) -> str:
        return f"bad-{self.name}"

    def bad_policy(self) -> FaultyPolicy:
        """A fresh bad policy of this case."""
        return FaultyPolicy(self.policy_name, self.fault, wake_at=self.wake_at)


def _message(case: str, text: str) -> str:
    return f"policy 'bad-{case}': {text}"


CASES: tuple[Case, ...] = (
    Case("unknown-vehicle", one_vehicle, _unknown_vehicle,
         _message("unknown-vehicle", "control for vehicle 7, which is not in service")),
    Case("beyond-capacity", lambda: one_vehicle(capacity=1), _full_vehicle,
         _message("beyond-capacity", "vehicle 0: pick 1 exceeds capacity 1")),
    Case("pick-on-board", one_vehicle, _pick_rider,
         _message("pick-on-board", "vehicle 0: pick 0, who is not waiting (in vehicle 0)")),
    Case("reject-on-board", one_vehicle, _reject_rider,
         _message("reject-on-board", "rejects passenger 0, who is not waiting (in vehicle 0)")),
    Case("pick-and-reject", one_vehicle, _reject_and_pick,
         _message("pick-and-reject", "vehicle 0: pick 0, whom it rejects now")),
    # One vehicle serving one passenger at a time: the second waits past its 60 s and expires.
    Case("pick-expired", one_vehicle, _pick_expired,
         _message("pick-expired", "vehicle 0: pick 1, who is not waiting (rejected (deadline))"),
         limits=ServiceLimits(max_wait_s=60.0)),
    Case("drop-not-on-board", one_vehicle, _drop_waiting,
         _message("drop-not-on-board", "vehicle 0: drop 0, who is not on board")),
    Case("pick-by-leaving-vehicle", leaving_vehicle, _pick_by_leaving,
         _message("pick-by-leaving-vehicle", "vehicle 0 is leaving and cannot pick 1")),
    Case("duplicated-stop", one_vehicle, _duplicate_stop,
         _message("duplicated-stop", "vehicle 0: pick 0 twice in its plan")),
    Case("picked-by-two-vehicles", two_vehicles, _picked_twice,
         _message("picked-by-two-vehicles", "vehicles 0 and 1 both plan pick 0")),
    Case("wake-up-not-after-now", one_vehicle, _wake_now,
         _message("wake-up-not-after-now", f"wake-up at {WAKE_S} is not after now ({WAKE_S})"), wake_at=WAKE_S),
    Case("not-a-stop", one_vehicle, _not_a_stop,
         _message("not-a-stop", "vehicle 0: (1, 0) is not a Stop")),
    Case("no-such-passenger", one_vehicle, _no_such_passenger,
         _message("no-such-passenger", "vehicle 0: passenger 99 does not exist")),
)


def case(name: str) -> Case:
    """The case called ``name``."""
    found = [c for c in CASES if c.name == name]
    if not found:
        raise KeyError(f"no conformance case {name!r}; known: {', '.join(c.name for c in CASES)}")
    return found[0]


# ------------------------------------------------------------------------------------ running them
def run_scenario(
    scenario: Scenario, policy: Policy, engine: str, *, seed: int = 1, check: bool = True,
    objective: Objective | None = None, monitor: Monitor | None = None, limits: ServiceLimits = NO_LIMITS,
) -> RunResult:
    """Run ``policy`` on ``scenario`` in the engine called ``engine`` (``builtin``, ``sumo``, ...)."""
    run = load_engine(engine)
    opts = RunOptions(check=check, engine=engine, max_wait_s=limits.as_dict()["max_wait_s"],
                      max_delay_s=limits.as_dict()["max_delay_s"])
    return run(scenario, scenario.fleet, scenario.requests, policy, objective or Objective(), stop=scenario.stop,
               seed=seed, opts=opts, monitor=monitor)


def refusal(case: Case, engine: str) -> str | None:
    """The :class:`PolicyError` message ``engine`` raises at the case's bad decision; ``None`` if it raised none."""
    try:
        run_scenario(case.scenario(), case.bad_policy(), engine, limits=case.limits)
    except PolicyError as exc:
        return str(exc)
    return None


__all__ = ["CASES", "Case", "FaultyPolicy", "Scenario", "case", "conformance_grid", "grid_scenario", "leaving_vehicle",
           "one_vehicle", "refusal", "run_scenario", "scenarios", "serve", "two_vehicles"]
