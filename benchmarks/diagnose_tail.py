"""Why ``rhc``'s tail passengers wait and ride far longer than ``gh``'s on realistic travel times.

Not a test. Two parts, both written to one JSON file (``--out``) and a human-readable text file next to
it (same name, ``.txt``):

1. **The committed passenger tables** of the travel-time records (``docs/records/tt-builtin-free``,
   ``tt-builtin-calibrated``, ``tt-sumo-free``, ``tt-sumo-online``): per setting and method, the cohort's
   wait and ride quantiles and its tail passengers (largest wait + ride), with request time and direct
   (free-flow) trip time.
2. **Reruns** of the ``rhc`` and ``gh`` runs of the settings named by ``--rerun``, each rebuilt from its
   record's ``sweep.json`` entry and run in this process with the policy wrapped (nothing of the policy is
   changed: the wrapper only looks at each decision). The passenger table of every rerun is checked
   against the committed one (the SHA-256 the record holds). From the decisions and the event log (the
   table ``rsopt run --trace`` writes as ``events.csv``) it measures, for both methods:

   - how often a vehicle with riders on board turns to a new pickup, and how often a vehicle's first stop
     (its target) is replaced before it is reached, a rider's drop-off included;
   - each rider's ride against its direct time on the planning network, and the part of the ride spent
     on legs that end at other passengers' pickups (and whether those passengers asked after the rider
     was picked up);
   - how often a waiting passenger is passed over: the vehicle with a free seat that reaches it soonest
     is sent, at a decision, to a stop farther away (or idles), and what it is sent to;
   - for ``rhc``, at the full solves where that happens (and where a loaded vehicle takes a pickup over
     its own riders' drop-offs), the subproblem's terms of the chosen pair and of the rejected one: the
     immediate reward ``r``, split into its travel-time part and its age part (the time the passenger has
     already waited or ridden), and the future reward ``F``; plus the lead time ``τ̂ − t`` of the chosen
     pairs against the discount length ``Λ``.

Usage (from the repository root; the built-in settings take seconds a run, the SUMO ones about 20 s)::

    python benchmarks/diagnose_tail.py --out benchmarks/results/rhc_tail.json
    python benchmarks/diagnose_tail.py --rerun tt-builtin-calibrated --seeds 103 --out /tmp/tail.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
import types
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rsopt.core.methods import make_policy
from rsopt.core.metrics import passenger_table, summarize
from rsopt.core.model import Decision, Event, Objective, RunSetup, StateView, StopKind
from rsopt.engines.base import load_engine, stop_rule
from rsopt.experiment.runner import run_policy, source_commit
from rsopt.experiment.spec import RunSpec
from rsopt.experiment.store import _keys
from rsopt.experiment.sweep import spec_from_json
from rsopt.solvers.rhc.params import CHOSEN

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ("tt-builtin-free", "tt-builtin-calibrated", "tt-sumo-free", "tt-sumo-online")
DEFAULT_RERUN = ("tt-builtin-free", "tt-builtin-calibrated", "tt-sumo-online")
METHODS = ("rhc", "gh")
SEEDS = (101, 102, 103, 104, 105)
#: rhc override sets tried against the diagnosis: the discount length and the distance normaliser scaled to the
#: calibrated trips, a promised-ride charge, and the threshold rule made stricter.
DEFAULT_VARIANTS = ("discount_scale=135", "discount_scale=240", "D_m=6800", "ride_charge=1")
TAIL_ROWS = 8  # tail passengers listed per setting and method


# ============================================================================ part 1: the committed tables
def committed_passengers(record: str, method: str) -> pd.DataFrame:
    """The committed passenger tables of ``method`` in ``record``, all seeds, one frame."""
    frames = [pd.read_csv(f) for f in sorted((ROOT / "docs/records" / record / "runs").glob(
        f"nyc-10x10-{method}-s*.passengers.csv.gz"))]
    return pd.concat(frames, ignore_index=True)


def q(x: pd.Series | np.ndarray, p: float) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.quantile(a, p)) if len(a) else math.nan


def committed_summary() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for rec in RECORDS:
        out[rec] = {}
        for m in METHODS:
            df = committed_passengers(rec, m)
            c = df[df["measured"]].copy()
            c["total_s"] = c["wait_s"] + c["travel_s"]
            tail = c.sort_values("total_s", ascending=False).head(TAIL_ROWS)
            out[rec][m] = {
                "cohort": int(len(c)),
                "cohort_not_delivered": int((c["status"] != "delivered").sum()),
                "wait_s": {"p50": q(c["wait_s"], .5), "p95": q(c["wait_s"], .95), "max": float(c["wait_s"].max())},
                "ride_s": {"p50": q(c["travel_s"], .5), "p95": q(c["travel_s"], .95),
                           "max": float(c["travel_s"].max())},
                "direct_free_s_mean": float(c["direct_s"].mean()),
                "ride_over_direct_free_p95": q(c["travel_s"] / c["direct_s"], .95),
                "tail": [{"seed": int(r.seed), "passenger": int(r.passenger), "request_s": float(r.request_s),
                          "wait_s": float(r.wait_s), "ride_s": float(r.travel_s),
                          "direct_free_s": float(r.direct_s)} for r in tail.itertuples()],
            }
        g, r = out[rec]["gh"], out[rec]["rhc"]
        out[rec]["rhc_over_gh"] = {"wait_p95": r["wait_s"]["p95"] / g["wait_s"]["p95"],
                                   "ride_p95": r["ride_s"]["p95"] / g["ride_s"]["p95"]}
    return out


# ============================================================================ part 2: the instrumented reruns
@dataclass
class Log:
    """What the wrapper saw: one entry per decision that changed a plan, and rhc's subproblem terms."""

    v_ref: float = 1.0
    direct_plan_s: dict[int, float] = field(default_factory=dict)  # passenger -> direct time, planning network
    retarget: Counter[str] = field(default_factory=Counter)
    drop_postponed: Counter[int] = field(default_factory=Counter)  # rider -> times its drop stopped being first
    passed_over: Counter[int] = field(default_factory=Counter)  # passenger -> times passed over
    passed_to: Counter[str] = field(default_factory=Counter)  # what the vehicle was sent to instead
    passed_terms: list[dict[str, float]] = field(default_factory=list)  # rhc: chosen vs rejected pickup
    passed_not_in_s: int = 0  # rhc full solves: the rejected pickup was not among the vehicle's options
    passed_threshold: int = 0  # rhc: the pass-over came from the threshold rule
    loaded_terms: list[dict[str, float]] = field(default_factory=list)  # rhc: pickup chosen over own drops
    lead_s: list[float] = field(default_factory=list)  # rhc: τ̂ − t of every chosen pair
    f_share: list[float] = field(default_factory=list)  # rhc: F / (r + F) of every chosen pair
    horizon_s: list[float] = field(default_factory=list)  # rhc: H_k of every full solve
    decisions: int = 0


class Recorder:
    """A policy wrapper: delegates every call to ``inner`` and records what each decision did.

    For ``rhc`` it also keeps the subproblem and solution of each full solve (by wrapping the instance's
    own solve step, whose result it passes through unchanged).
    """

    def __init__(self, inner: Any, objective: Objective) -> None:
        self.inner = inner
        self.name = inner.name
        self.node_arrival_epochs = inner.node_arrival_epochs
        self.log = Log()
        self._mu_w = objective.mu_w
        self._mu_y = objective.mu_y
        self._T = objective.horizon_T
        self._last: tuple[Any, Any] | None = None
        self._now = 0.0
        solve = getattr(inner, "_solve", None)
        if solve is not None:
            def _solve(_self: Any, sp: Any, t: float) -> tuple[Any, Any]:
                sol, fault = solve(sp, t)
                self._last = (sp, sol)
                return sol, fault
            inner._solve = types.MethodType(_solve, inner)

    @property
    def parameters(self) -> Any:
        return self.inner.parameters

    def start(self, setup: RunSetup) -> None:
        self.inner.start(setup)
        self.log.v_ref = float(max(setup.fleet.speed))

    def decide(self, state: StateView, events: Sequence[Event]) -> Decision | None:
        self._last = None
        self._now = state.time
        d = self.inner.decide(state, events)
        self.log.decisions += 1
        for i, p in state.onboard.items():
            if i not in self.log.direct_plan_s and p.destination is not None:
                self.log.direct_plan_s[i] = state.network.distance(p.origin, p.destination) / self.log.v_ref
        if d is None:
            return d
        terms = self._terms(d) if self._last is not None else None
        if terms is not None and d.stats.get("H_k") is not None and math.isfinite(float(d.stats["H_k"])):
            self.log.horizon_s.append(float(d.stats["H_k"]))
        if d.controls:
            self._observe(state, d, terms)
        return d

    # ------------------------------------------------------------------ rhc's subproblem terms
    def _terms(self, d: Decision) -> dict[int, dict[tuple[int, int], tuple[float, float, float]]] | None:
        """Per vehicle id: ``(kind, passenger) -> (r, F, τ̂)`` of its options.

        Also logs the lead ``τ̂ − t`` and the ``F`` share of every chosen pair.
        """
        assert self._last is not None
        sp, sol = self._last
        if sol is None:
            return None
        out: dict[int, dict[tuple[int, int], tuple[float, float, float]]] = defaultdict(dict)
        for p in range(sp.n_pairs):
            j = int(sp.vehicles[int(sp.pair_vehicle[p])])
            out[j][(int(sp.pair_kind[p]), int(sp.pair_passenger[p]))] = (float(sp.r[p]), float(sp.F[p]),
                                                                         float(sp.tau[p]))
        for c in np.asarray(sol.choice).tolist():
            if c >= 0:
                r, f = float(sp.r[c]), float(sp.F[c])
                self.log.lead_s.append(float(sp.tau[c]) - self._now)
                if r + f > 0:
                    self.log.f_share.append(f / (r + f))
        return out

    def _age(self, state: StateView, kind: int, i: int) -> float:
        p = state.passenger(i)
        return state.time - (p.request_time if kind == StopKind.PICK else p.pickup_time)

    def _mu(self, kind: int) -> float:
        return self._mu_w if kind == StopKind.PICK else self._mu_y

    # ------------------------------------------------------------------ what the decision did
    def _observe(self, state: StateView, d: Decision,
                 terms: dict[int, dict[tuple[int, int], tuple[float, float, float]]] | None) -> None:
        lg = self.log
        for j, plan in d.controls.items():
            v = state.vehicles[j]
            old = v.plan[0] if v.plan else None
            new = plan[0] if plan else None
            if old is None or new == old:
                continue
            lg.retarget["target_replaced"] += 1
            lg.retarget[f"replaced_{_kind(old)}_by_{_kind(new)}"] += 1
            if old.kind is StopKind.DROP:
                lg.drop_postponed[int(old.passenger)] += 1
            if v.load > 0 and new is not None and new.kind is StopKind.PICK:
                lg.retarget["loaded_turn_to_pickup"] += 1
                lg.retarget[f"loaded_turn_to_pickup_{d.kind}"] += 1
        for j, plan in d.controls.items():
            v = state.vehicles[j]
            new = plan[0] if plan else None
            if v.load > 0 and new is not None and new.kind is StopKind.PICK and v.plan[:1] != plan[:1]:
                self._loaded_terms(state, j, new, terms)
        self._pass_over(state, d, terms)

    def _loaded_terms(self, state: StateView, j: int, new: Any,
                      terms: dict[int, dict[tuple[int, int], tuple[float, float, float]]] | None) -> None:
        """rhc: a loaded vehicle sent to a pickup at a full solve: its terms against its best own drop."""
        if terms is None or j not in terms:
            return
        opts = terms[j]
        chosen = opts.get((int(StopKind.PICK), int(new.passenger)))
        drops = [(k, v) for k, v in opts.items() if k[0] == int(StopKind.DROP)]
        if chosen is None or not drops:
            return
        (dk, di), (dr, dF, dtau) = max(drops, key=lambda kv: kv[1][0] + kv[1][1])
        r, f, tau = chosen
        self.log.loaded_terms.append(self._compare(state, (int(StopKind.PICK), int(new.passenger)), (r, f, tau),
                                                   (dk, di), (dr, dF, dtau)))

    def _compare(self, state: StateView, ck: tuple[int, int], c: tuple[float, float, float],
                 lk: tuple[int, int], lo: tuple[float, float, float]) -> dict[str, float]:
        """The chosen pair ``c`` against the rejected ``lo``: value gap, ``r`` gap (travel and age parts), ``F`` gap."""
        t = state.time
        travel = self._mu(ck[0]) * (-(c[2] - t)) - self._mu(lk[0]) * (-(lo[2] - t))
        age = self._mu(ck[0]) * (-self._age(state, *ck)) - self._mu(lk[0]) * (-self._age(state, *lk))
        return {"gap": (c[0] + c[1]) - (lo[0] + lo[1]), "r_gap": c[0] - lo[0], "F_gap": c[1] - lo[1],
                "r_gap_travel": travel, "r_gap_age": age, "lead_chosen_s": c[2] - t, "lead_rejected_s": lo[2] - t,
                "age_chosen_s": self._age(state, *ck), "age_rejected_s": self._age(state, *lk)}

    def _pass_over(self, state: StateView, d: Decision,
                   terms: dict[int, dict[tuple[int, int], tuple[float, float, float]]] | None) -> None:
        """A waiting passenger whose soonest free-seat vehicle is sent farther (or to idle) by this decision."""
        lg = self.log
        free = [j for j, v in state.vehicles.items() if v.load < v.capacity and not v.leaving]
        if not free or not state.waiting:
            return
        wait_ids = list(state.waiting)
        pos = [state.vehicles[j].position for j in free]
        dm = state.network.distance_matrix(pos, [state.waiting[i].origin for i in wait_ids])
        for col, i in enumerate(wait_ids):
            k = int(np.argmin(dm[:, col]))
            j = free[k]
            if j not in d.controls:
                continue
            plan = d.controls[j]
            new = plan[0] if plan else None
            if new is not None and new.kind is StopKind.PICK and int(new.passenger) == i:
                continue
            if new is None:
                what = "idle"
            else:
                c = (state.waiting[int(new.passenger)].origin if new.kind is StopKind.PICK
                     else state.onboard[int(new.passenger)].destination)
                assert c is not None
                if state.network.distance(state.vehicles[j].position, c) <= dm[k, col]:
                    continue  # sent to something nearer: not passed over
                if new.kind is StopKind.DROP:
                    what = "a rider's drop-off"
                else:
                    newer = state.waiting[int(new.passenger)].request_time > state.waiting[i].request_time
                    what = "a newer request's pickup" if newer else "an older request's pickup"
            lg.passed_over[i] += 1
            lg.passed_to[what] += 1
            if d.kind == "threshold":
                lg.passed_threshold += 1
                continue
            if terms is None:
                continue
            opts = terms.get(j, {})
            lo = opts.get((int(StopKind.PICK), i))
            if lo is None:
                lg.passed_not_in_s += 1
                continue
            if new is None:
                continue
            ck = (int(new.kind), int(new.passenger))
            ch = opts.get(ck)
            if ch is not None:
                lg.passed_terms.append(self._compare(state, ck, ch, (int(StopKind.PICK), i), lo))


def _kind(s: Any) -> str:
    return "idle" if s is None else ("pickup" if s.kind is StopKind.PICK else "dropoff")


def find_spec(record: str, method: str, seed: int) -> tuple[RunSpec, str]:
    """The run spec of ``method``/``seed`` in ``record``'s ``sweep.json`` and the passengers' committed SHA-256."""
    doc = json.loads((ROOT / "docs/records" / record / "sweep.json").read_text())
    for entry in doc["runs"]:
        if entry["method"] == method and int(entry["seed"]) == seed:
            rec = json.loads((ROOT / "docs/records" / record / "runs" / f"{entry['key']}.json").read_text())
            return spec_from_json(entry), str(rec["passengers_sha256"])
    raise SystemExit(f"{record}: no {method} run of seed {seed}")


def rider_legs(events: pd.DataFrame, requests_t: np.ndarray) -> pd.DataFrame:
    """Per delivered rider: pickup, drop-off and the other stops its vehicle made in between."""
    ev = events[events["event"].isin(["pickup", "dropoff"])]
    rows = []
    for vid, g in ev.groupby("vehicle", sort=False):
        t = g["time"].to_numpy()
        kind = g["event"].to_numpy()
        pas = g["passenger"].to_numpy()
        start = {int(p): n for n, (k, p) in enumerate(zip(kind, pas, strict=True)) if k == "pickup"}
        for n, (k, p) in enumerate(zip(kind, pas, strict=True)):
            if k != "dropoff" or int(p) not in start:
                continue
            a = start[int(p)]
            prev = t[a]
            pick_leg = drop_leg = 0.0
            n_pick = n_drop = n_later = 0
            for m in range(a + 1, n):
                leg = t[m] - prev
                prev = t[m]
                if kind[m] == "pickup":
                    pick_leg += leg
                    n_pick += 1
                    n_later += int(requests_t[int(pas[m])] > t[a])
                else:
                    drop_leg += leg
                    n_drop += 1
            rows.append({"passenger": int(p), "vehicle": int(vid), "pickup_s": t[a], "ride_s": t[n] - t[a],
                         "other_pickups": n_pick, "other_pickups_asked_after": n_later, "pickup_legs_s": pick_leg,
                         "other_drops": n_drop, "drop_legs_s": drop_leg, "last_leg_s": t[n] - prev})
    return pd.DataFrame(rows)


def rerun_one(record: str, method: str, seed: int) -> dict[str, Any]:
    spec, sha = find_spec(record, method, seed)
    inst = spec.load_instance()
    opts, objective = spec.options, Objective(omega=spec.omega)
    stop = stop_rule(inst, opts)
    rec = Recorder(spec.variant.make(), objective)
    w0 = time.perf_counter()
    result = run_policy(inst, rec, load_engine(opts.engine), seed=spec.seed, objective=objective, opts=opts,
                        stop=stop)
    wall = time.perf_counter() - w0
    pas = passenger_table(result)
    keyed = pas.copy()
    for col, val in reversed(list(_keys(spec).items())):
        keyed.insert(0, col, val)
    csv = keyed.to_csv(index=False, float_format="%.6f", lineterminator="\n")
    same = hashlib.sha256(csv.encode()).hexdigest() == sha
    legs = rider_legs(result.events, np.asarray(result.requests.time, dtype=float))
    lg = rec.log
    legs["direct_plan_s"] = legs["passenger"].map(lg.direct_plan_s)
    legs["direct_free_s"] = legs["passenger"].map(pas.set_index("passenger")["direct_s"])
    legs["drop_postponed"] = legs["passenger"].map(lambda i: lg.drop_postponed.get(int(i), 0))
    cohort = set(pas.loc[pas["measured"], "passenger"].astype(int))
    legs["cohort"] = legs["passenger"].isin(cohort)
    ev = result.events
    n_pick = int((ev["event"] == "pickup").sum())
    n_drop = int((ev["event"] == "dropoff").sum())
    loaded_pickups = int(((ev["event"] == "pickup") & (ev["load"] >= 2)).sum())
    waits = pas.set_index("passenger")
    return {"record": record, "method": method, "seed": seed, "matches_committed": bool(same), "wall_s": wall,
            "pickups": n_pick, "dropoffs": n_drop, "pickups_with_riders_on_board": loaded_pickups,
            "log": lg, "legs": legs, "passengers": waits, "cohort": cohort}


def pct(a: Sequence[float], p: float) -> float | None:
    return float(np.quantile(np.asarray(a, dtype=float), p)) if len(a) else None


def aggregate(runs: list[dict[str, Any]], method: str) -> dict[str, Any]:
    """One setting and method, all its rerun seeds, as plain numbers."""
    stops = sum(r["pickups"] + r["dropoffs"] for r in runs)
    picks = sum(r["pickups"] for r in runs)
    ret: Counter[str] = Counter()
    passed_to: Counter[str] = Counter()
    for r in runs:
        ret.update(r["log"].retarget)
        passed_to.update(r["log"].passed_to)
    legs = pd.concat([r["legs"].assign(seed=r["seed"]) for r in runs], ignore_index=True)
    c = legs[legs["cohort"]].copy()
    c["excess_s"] = c["ride_s"] - c["direct_plan_s"]
    cut = q(c["ride_s"], .95)
    tail = c[c["ride_s"] >= cut]
    body = c[c["ride_s"] < cut]

    def ride_block(x: pd.DataFrame) -> dict[str, Any]:
        if not len(x):
            return {"riders": 0}
        pk = x["other_pickups"].sum()
        return {"riders": int(len(x)), "ride_s_mean": float(x["ride_s"].mean()),
                "direct_plan_s_mean": float(x["direct_plan_s"].mean()),
                "direct_plan_over_free_mean": float((x["direct_plan_s"] / x["direct_free_s"]).mean()),
                "drop_postponed_mean": float(x["drop_postponed"].mean()),
                "ride_over_direct_plan_mean": float((x["ride_s"] / x["direct_plan_s"]).mean()),
                "other_pickups_mean": float(x["other_pickups"].mean()),
                "other_pickups_asked_after_share": float(x["other_pickups_asked_after"].sum() / pk) if pk else None,
                "other_drops_mean": float(x["other_drops"].mean()),
                "share_of_ride_on_legs_to_other_pickups": float(x["pickup_legs_s"].sum() / x["ride_s"].sum()),
                "share_of_ride_on_legs_to_other_drops": float(x["drop_legs_s"].sum() / x["ride_s"].sum())}

    passed = [n for r in runs for n in r["log"].passed_over.values()]
    cohort_passed = [r["log"].passed_over.get(i, 0) for r in runs for i in r["cohort"]]
    # The cohort's waiting tail: the 5% longest waits, and how often those passengers were passed over.
    wt = [(float(r["passengers"].loc[i, "wait_s"]), r["log"].passed_over.get(i, 0)) for r in runs for i in r["cohort"]]
    wcut = pct([w for w, _ in wt], .95) or 0.0
    tail_passed = [n for w, n in wt if w >= wcut]
    body_passed = [n for w, n in wt if w < wcut]
    postponed = [r["log"].drop_postponed.get(i, 0) for r in runs for i in r["cohort"]]
    out: dict[str, Any] = {
        "seeds": [r["seed"] for r in runs],
        "matches_committed": {str(r["seed"]): r["matches_committed"] for r in runs},
        "wall_s": sum(r["wall_s"] for r in runs),
        "decisions": sum(r["log"].decisions for r in runs),
        "stops_reached": stops,
        "pickups": picks,
        "pickups_with_riders_on_board_share": sum(r["pickups_with_riders_on_board"] for r in runs) / picks,
        "target_replaced_per_100_stops": 100 * ret["target_replaced"] / stops,
        "loaded_turn_to_pickup_per_100_pickups": 100 * ret["loaded_turn_to_pickup"] / picks,
        "retarget_counts": dict(sorted(ret.items())),
        "cohort_drop_postponed_mean": float(np.mean(postponed)) if postponed else None,
        "cohort_drop_postponed_max": int(max(postponed)) if postponed else None,
        "ride_cohort": ride_block(c),
        "ride_cohort_tail_p95": {**ride_block(tail), "ride_cut_s": cut},
        "ride_cohort_below_p95": ride_block(body),
        "passed_over_instances": int(sum(passed)),
        "passed_over_per_passenger_mean_cohort": float(np.mean(cohort_passed)) if cohort_passed else None,
        "passed_over_mean_cohort_wait_tail_p95": float(np.mean(tail_passed)) if tail_passed else None,
        "passed_over_mean_cohort_wait_below_p95": float(np.mean(body_passed)) if body_passed else None,
        "cohort_wait_cut_p95_s": wcut,
        "passed_over_sent_to": dict(passed_to.most_common()),
        "tail_riders": [{"seed": int(r.seed), "passenger": int(r.passenger), "ride_s": float(r.ride_s),
                         "direct_plan_s": float(r.direct_plan_s), "other_pickups": int(r.other_pickups),
                         "other_pickups_asked_after": int(r.other_pickups_asked_after),
                         "drop_postponed": int(r.drop_postponed)}
                        for r in c.sort_values("ride_s", ascending=False).head(5).itertuples()],
        "tail_waiters": sorted(({"seed": r["seed"], "passenger": i, "wait_s": float(r["passengers"].loc[i, "wait_s"]),
                                 "passed_over": r["log"].passed_over.get(i, 0)} for r in runs for i in r["cohort"]),
                               key=lambda x: -float(x["wait_s"]))[:5],
    }
    if method == "rhc":
        out["rhc_terms"] = rhc_terms(runs)
    return out


def rhc_terms(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The subproblem's terms at the decisions that pass a waiting passenger over or turn a loaded vehicle."""
    pt = [t for r in runs for t in r["log"].passed_terms]
    lt = [t for r in runs for t in r["log"].loaded_terms]
    lead = [x for r in runs for x in r["log"].lead_s]
    share = [x for r in runs for x in r["log"].f_share]
    hk = [x for r in runs for x in r["log"].horizon_s]
    lam = CHOSEN.discount_scale or math.nan

    def block(ts: list[dict[str, float]]) -> dict[str, Any]:
        if not ts:
            return {"n": 0}
        age_decides = [t for t in ts if t["r_gap_travel"] <= 0 < t["r_gap_age"]]
        f_decides = [t for t in ts if t["gap"] > 0 and t["r_gap"] <= 0]
        return {"n": len(ts),
                "share_chosen_farther_but_younger": len(age_decides) / len(ts),
                "share_won_by_F_against_r": len(f_decides) / len(ts),
                "r_gap_travel_median": pct([t["r_gap_travel"] for t in ts], .5),
                "r_gap_age_median": pct([t["r_gap_age"] for t in ts], .5),
                "F_gap_median": pct([t["F_gap"] for t in ts], .5),
                "abs_F_gap_over_abs_r_gap_median": pct([abs(t["F_gap"]) / abs(t["r_gap"]) for t in ts
                                                        if t["r_gap"] != 0], .5),
                "age_chosen_s_median": pct([t["age_chosen_s"] for t in ts], .5),
                "age_rejected_s_median": pct([t["age_rejected_s"] for t in ts], .5),
                "lead_chosen_s_median": pct([t["lead_chosen_s"] for t in ts], .5),
                "lead_rejected_s_median": pct([t["lead_rejected_s"] for t in ts], .5)}

    passed_full = sum(len(r["log"].passed_terms) for r in runs)
    not_in_s = sum(r["log"].passed_not_in_s for r in runs)
    thr = sum(r["log"].passed_threshold for r in runs)
    med = pct(lead, .5)
    return {
        "passed_over_at_threshold_rule": thr,
        "passed_over_at_full_solve_not_in_S_j": not_in_s,
        "passed_over_at_full_solve_compared": passed_full,
        "passed_over_terms": block(pt),
        "loaded_pickup_over_own_drop_terms": block(lt),
        "chosen_lead_s_median": med,
        "chosen_lead_s_p90": pct(lead, .9),
        "discount_at_median_lead": math.exp(-med / lam) if med is not None else None,
        "chosen_F_share_median": pct(share, .5),
        "H_k_s_median": pct(hk, .5),
    }


def variant_run(record: str, seed: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """``rhc`` with ``overrides`` on the run settings of ``record``'s seed: the cohort's WS, p95 wait and ride."""
    spec, _ = find_spec(record, "rhc", seed)
    inst = spec.load_instance()
    opts, objective = spec.options, Objective(omega=spec.omega)
    policy = make_policy("rhc", overrides)
    result = run_policy(inst, policy, load_engine(opts.engine), seed=seed, objective=objective, opts=opts,
                        stop=stop_rule(inst, opts))
    pas = passenger_table(result)
    s = summarize(result, pas)
    c = pas[pas["measured"]]
    return {"seed": seed, "cohort_ws": float(s["cohort"]["weighted_sum"]), "unserved": int(s["cohort"]["unserved"]),
            "wait_s": c["wait_s"].tolist(), "ride_s": c["travel_s"].tolist()}


def variants(record: str, seeds: list[int], names: list[str]) -> dict[str, Any]:
    """Each override set of ``names`` (``name=value+...``) against ``gh``'s committed cohort WS, seed by seed."""
    gh = {}
    for f in sorted((ROOT / "docs/records" / record / "runs").glob("nyc-10x10-gh-s*.json")):
        rec = json.loads(f.read_text())
        gh[int(rec["row"]["seed"])] = float(rec["row"]["cohort_weighted_sum"])
    out: dict[str, Any] = {}
    for name in ["", *names]:
        over = dict(kv.split("=", 1) for kv in name.split("+") if kv)
        parsed = {k: (float(v) if v.replace(".", "", 1).isdigit() else v) for k, v in over.items()}
        runs = [variant_run(record, s, parsed) for s in seeds]
        ratios = [r["cohort_ws"] / gh[r["seed"]] for r in runs]
        waits = [w for r in runs for w in r["wait_s"]]
        rides = [y for r in runs for y in r["ride_s"]]
        out[name or "rhc (as committed)"] = {
            "ws_over_gh_per_seed": ratios, "ws_over_gh_geomean": float(np.exp(np.mean(np.log(ratios)))),
            "cohort_unserved": sum(r["unserved"] for r in runs), "wait_p95_s": pct(waits, .95),
            "ride_p95_s": pct(rides, .95), "ride_max_s": max(rides), "wait_max_s": max(waits)}
        label = name or "rhc (as committed)"
        print(f"{record} rhc {label}: WS/gh {out[label]['ws_over_gh_geomean']:.3f}", file=sys.stderr)
    return out


def readings() -> dict[str, Any]:
    """The controller's readings that are fixed lengths (seconds, or planning meters: seconds at ``v_ref``)."""
    obj = Objective()
    return {"discount_scale_s": CHOSEN.discount_scale, "D_m": CHOSEN.D_m, "theta": CHOSEN.theta, "mu": CHOSEN.mu,
            "W_max_s": obj.w_max, "Y_max_s": obj.y_max, "T_s": obj.horizon_T}


def text_report(doc: dict[str, Any]) -> str:
    lines = [f"rhc tail diagnosis (commit {doc['commit']})", "", "1. committed cohort tables (all seeds)"]
    for rec, d in doc["committed"].items():
        for m in METHODS:
            x = d[m]
            w, y = x["wait_s"], x["ride_s"]
            lines.append(f"  {rec:22s} {m:3s} cohort {x['cohort']}, not delivered {x['cohort_not_delivered']}; "
                         f"wait p50/p95/max {w['p50']:.0f}/{w['p95']:.0f}/{w['max']:.0f} s; "
                         f"ride p50/p95/max {y['p50']:.0f}/{y['p95']:.0f}/{y['max']:.0f} s")
        lines.append(f"  {rec:22s} rhc/gh p95 wait {d['rhc_over_gh']['wait_p95']:.2f}, p95 ride "
                     f"{d['rhc_over_gh']['ride_p95']:.2f}")
        for t in d["rhc"]["tail"][:4]:
            lines.append(f"      rhc tail: seed {t['seed']} passenger {t['passenger']} request {t['request_s']:.0f} s "
                         f"wait {t['wait_s']:.0f} s ride {t['ride_s']:.0f} s direct(free) {t['direct_free_s']:.0f} s")
    lines += ["", "2. reruns"]
    for rec, d in doc["reruns"].items():
        for m, x in d.items():
            lines.append(f"  {rec} {m}: seeds {x['seeds']} match committed {x['matches_committed']}")
            for k, v in x.items():
                if k in ("seeds", "matches_committed"):
                    continue
                lines.append(f"    {k}: {json.dumps(v, default=_num)}")
    lines += ["", "3. fixed readings", f"  {json.dumps(doc['readings'])}"]
    for rec, res in doc.get("variants", {}).items():
        lines += ["", f"4. rhc variants on {rec} (cohort WS over gh's committed, geometric mean over seeds)"]
        for name, v in res.items():
            lines.append(f"  {name}: {json.dumps(v, default=_num)}")
    return "\n".join(lines) + "\n"


def _num(x: Any) -> Any:
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    raise TypeError(type(x))


def _finite(x: Any) -> Any:
    """``x`` with every NaN or infinite number as None (null): strict JSON has no NaN."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)) and not np.isfinite(x):
        return None
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--rerun", default=",".join(DEFAULT_RERUN),
                    help="records whose rhc and gh runs are rerun, comma-separated (empty: none)")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                    help="rhc override sets (name=value+...) run on --variants-on, comma-separated (empty: none)")
    ap.add_argument("--variants-on", default="tt-builtin-calibrated,tt-sumo-online",
                    help="the records whose settings they run on, comma-separated")
    ap.add_argument("--out", required=True, help="the JSON file; the text report goes next to it (.txt)")
    args = ap.parse_args(argv)
    import os

    os.chdir(ROOT)  # the records name their travel-time files relative to the repository
    seeds = [int(s) for s in args.seeds.split(",") if s]
    doc: dict[str, Any] = {"commit": source_commit(), "seeds": seeds, "committed": committed_summary(),
                           "readings": readings(), "reruns": {}}
    for rec in [r for r in args.rerun.split(",") if r]:
        doc["reruns"][rec] = {}
        for m in METHODS:
            runs = []
            for s in seeds:
                r = rerun_one(rec, m, s)
                print(f"{rec} {m} seed {s}: matches committed {r['matches_committed']}, {r['wall_s']:.1f} s",
                      file=sys.stderr)
                runs.append(r)
            doc["reruns"][rec][m] = aggregate(runs, m)
    names = [v for v in args.variants.split(",") if v]
    if names:
        doc["variants"] = {rec: variants(rec, seeds, names) for rec in args.variants_on.split(",") if rec}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(_finite(doc), indent=1, default=_num, allow_nan=False) + "\n")
    out.with_suffix(".txt").write_text(text_report(doc))
    print(f"wrote {out} and {out.with_suffix('.txt')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
