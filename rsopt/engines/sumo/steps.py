"""The one step loop of a SUMO run: step SUMO, hand each step to the run, apply the stop rule.

Both kinds of run, the co-simulation (:mod:`rsopt.engines.sumo.cosim`) and SUMO's own dispatchers
(:mod:`rsopt.engines.sumo.peers`), step SUMO through :func:`run_steps`, so that the stop rule (the
time limit, the delivery target or the cohort, "no more events", the step limit) is applied in one place:
the target's test is the built-in engine's (:class:`~rsopt.engines.contract.Tally`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Protocol

from rsopt.core.model import Requests, round_time
from rsopt.core.records import EndKind, EndReason, Monitor, StopRule
from rsopt.engines.contract import Tally, run_loop
from rsopt.engines.sumo.session import close_sumo, in_simulation, start_sumo
from rsopt.engines.sumo.settings import SumoSettings


class Stepper(Protocol):
    """What a run does at each SUMO step."""

    def observe(self, t: float, present: set[str]) -> int:
        """Read what happened in the step that ended at ``t`` (drop-offs told to the run's :class:`Tally`);
        return the measured deliveries so far.

        ``present`` holds the vehicles departed and not arrived.
        """
        ...

    def act(self, t: float) -> None:
        """Control SUMO after the observation (not called on the step that reached the delivery target)."""
        ...


@dataclass(frozen=True)
class Steps:
    """How the step loop ended.

    Attributes
    ----------
    end_reason
        Why the run ended.
    notes
        Notes of a partial run (interrupted, stopped by the monitor) or of the step limit.
    end_time
        The simulated time reached; the stop rule's end time when nothing more could happen.
    teleports
        Vehicles SUMO jumped ahead after they were stuck.
    """

    end_reason: EndReason
    notes: list[str]
    end_time: float
    teleports: int


def run_steps(
    sim: ModuleType, cmd: list[str], folder: Path, *, stepper: Stepper, stop: StopRule, tally: Tally,
    settings: SumoSettings, requests: Requests, monitor: Monitor | None,
) -> Steps:
    """Start SUMO with ``cmd``, step it until the stop rule ends the run, and close it (also on an error).

    Each step: SUMO steps; a step past the time limit ends the run unobserved; ``stepper.observe``;
    the delivery target or the cohort (``tally``, which the stepper tells of the drop-offs); ``stepper.act``;
    the monitor; "no more events" (every person delivered or
    gone from SUMO after the last request). ``settings.max_steps`` (by default the time limit's steps)
    bounds the loop.
    """
    limit = stop.limit
    max_steps = settings.max_steps or int(math.ceil(limit / settings.step_s)) + 2
    last_request = float(requests.time[-1]) if len(requests) else 0.0
    now, teleports = 0.0, 0

    def loop() -> EndReason:
        nonlocal now, teleports
        present: set[str] = set()
        for _ in range(max_steps):
            sim.simulationStep()
            t = round_time(sim.simulation.getTime())
            if t > limit + 1e-9:
                return EndReason.at_limit(stop)
            now = t
            teleports += int(sim.simulation.getStartingTeleportNumber())
            present = in_simulation(sim, present)
            delivered = stepper.observe(t, present)
            if tally.reached():
                return tally.reason()
            stepper.act(t)
            if monitor is not None:
                monitor(t, delivered)
            # Every person delivered, or gone from SUMO (refused routes): nothing more will happen.
            if t >= last_request + 2 * settings.step_s and sim.person.getIDCount() == 0:
                return EndReason(EndKind.NO_MORE_EVENTS)
        return EndReason(EndKind.STEP_LIMIT)

    start_sumo(sim, cmd, folder, settings.gui)
    try:
        end_reason, notes = run_loop(loop, lambda: now)
    finally:
        close_sumo(sim)  # SUMO writes its outputs (tripinfo) on close
    if end_reason.kind is EndKind.NO_MORE_EVENTS and stop.end_time is not None:
        now = stop.end_time
    if end_reason.kind is EndKind.STEP_LIMIT:
        notes.append(f"stopped at the step limit ({max_steps} steps of {settings.step_s:g} s)")
    return Steps(end_reason, notes, now, teleports)
