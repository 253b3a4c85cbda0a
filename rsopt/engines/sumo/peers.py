"""SUMO's own dispatchers (``greedy``, ``greedyClosest``, ...) on the inputs of a run, for comparison.

SUMO dispatches its taxis itself; the engine only steps it, to apply the stop rule and to read the
taxis' odometers at pickups and drop-offs. The passengers' times come from SUMO's tripinfo output.
"""

from __future__ import annotations

import math
import time as _time
from pathlib import Path
from types import ModuleType
from typing import Any

from rsopt.core.model import Fleet, Objective, Requests
from rsopt.core.records import Monitor, RunResult, StopRule
from rsopt.engines.contract import Tally, decision_table, short_note
from rsopt.engines.sumo.network import SumoNetwork
from rsopt.engines.sumo.settings import SumoSettings
from rsopt.engines.sumo.steps import run_steps
from rsopt.engines.sumo.tripinfo import parse_tripinfo, peer_events


class _PeerSteps:
    """Per step: who sits in which taxi, and the taxis' odometers (SUMO's dispatcher does the rest)."""

    def __init__(self, sim: ModuleType, n: int, tally: Tally) -> None:
        self.sim, self.tally = sim, tally
        self.onboard: list[set[str]] = [set() for _ in range(n)]
        self.odo_at: dict[tuple[str, int], float] = {}
        self.odo_end = [0.0] * n
        self.joined = [math.nan] * n

    def observe(self, t: float, present: set[str]) -> int:
        vehicle = self.sim.vehicle
        for j in range(len(self.onboard)):
            tid = f"t{j}"
            if tid not in present:
                continue
            if math.isnan(self.joined[j]):
                self.joined[j] = t
            odo = float(vehicle.getDistance(tid))
            self.odo_end[j] = odo
            now_in = set(vehicle.getPersonIDList(tid))
            for pid in now_in - self.onboard[j]:
                self.odo_at[("pickup", int(pid[1:]))] = odo
            for pid in self.onboard[j] - now_in:
                self.odo_at[("dropoff", int(pid[1:]))] = odo
                self.tally.dropoff(int(pid[1:]), t)
            self.onboard[j] = now_in
        return len(self.tally.delivered)

    def act(self, t: float) -> None:
        pass  # SUMO's dispatcher controls the taxis


def run_peer(
    sim: ModuleType, sn: SumoNetwork, fleet: Fleet, requests: Requests, policy: Any, objective: Objective,
    stop: StopRule, seed: int, settings: SumoSettings, monitor: Monitor | None, cmd: list[str], folder: Path,
) -> RunResult:
    """SUMO's own dispatcher on the same inputs; passengers' times read from SUMO's tripinfo output.

    SUMO is stepped only to apply the stop rule (drop-offs are counted as persons leave taxis) and to
    read the taxis' odometers at pickups and drop-offs, for the distance metrics.
    """
    wall0 = _time.perf_counter()
    tally = Tally(stop, requests)
    seen = _PeerSteps(sim, len(fleet), tally)
    steps = run_steps(sim, cmd, folder, stepper=seen, stop=stop, tally=tally, settings=settings,
                      requests=requests, monitor=monitor)
    now, end_reason, notes = steps.end_time, steps.end_reason, list(steps.notes)
    table, _ = parse_tripinfo(folder / "tripinfo.xml")
    events = peer_events(table, requests, fleet, seen.joined, seen.odo_at, seen.odo_end, now)
    drops = events[(events["event"] == "dropoff") & (events["time"] >= stop.warmup)].sort_values(
        ["time", "passenger"], kind="mergesort")
    measured = [int(i) for i in drops["passenger"]]
    if stop.cohort_rule:
        measured = list(tally.cohort)
        notes += tally.notes()
    elif stop.deliveries is not None:
        notes += short_note(stop, len(measured), end_reason)
        measured = measured[: stop.deliveries]
    notes.append(f"sumo: SUMO's own {policy.sumo_algorithm} dispatcher, period {policy.dispatch_period_s:g} s; "
                 f"times from tripinfo; step {settings.step_s:g} s, dwell {settings.pickup_dwell_s:g} s / "
                 f"{settings.dropoff_dwell_s:g} s")
    if steps.teleports:
        notes.append(f"sumo: {steps.teleports} teleports (vehicles jumped ahead after being stuck)")
    unserved = int(table["pickup_s"].isna().sum())
    if unserved:
        notes.append(f"sumo: {unserved} persons were not picked up by the end")
    return RunResult(
        events=events, decisions=decision_table([]),
        requests=requests, fleet=fleet, network=sn.network, objective=objective, stop=stop, policy=policy.name,
        seed=seed, end_reason=end_reason, end_time=now, measured=tuple(measured), notes=tuple(notes),
        wall_s=_time.perf_counter() - wall0,
    )
