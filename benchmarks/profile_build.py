"""Where one RHC decision spends its time: each step of the fast build, timed on a captured state.

Not a test. Runs ``rhc`` on ``nyc-midtown-1000`` (the fleet cut to ``--vehicles``, demand scaled with
it as in ``bench_scale.py``) up to ``--at`` simulated seconds, keeps the last state a decision saw,
and times every step of ``rsopt.solvers.rhc.fast.build_fast`` on it with ``timeit`` (a profiler inflates
Python-heavy code, so the steps are timed one by one). Prints one line per step, in ms.

Usage::

    python benchmarks/profile_build.py --vehicles 1000 --at 900
    python benchmarks/profile_build.py --vehicles 38 --at 1800
"""

from __future__ import annotations

import argparse
import time
import timeit
from collections.abc import Callable
from typing import Any

import numpy as np

from rsopt import instances
from rsopt.core.methods import make_policy
from rsopt.core.model import Objective, StateView
from rsopt.core.records import StopRule
from rsopt.engines.builtin import simulate
from rsopt.solvers.assignment import AssignmentSolver
from rsopt.solvers.rhc import CHOSEN, fast
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.context import make_context
from rsopt.solvers.rhc.horizon import planning_horizon
from rsopt.solvers.rhc.routes import future_owner, priority_ranks
from rsopt.solvers.subproblem import Subproblem


def capture(vehicles: int, at: float, seed: int) -> tuple[StateView, Any, float, Any]:
    """Run ``rhc`` to ``at``; the last state it decided on, the policy, the run's wall time, its decisions."""
    inst = instances.get("nyc-midtown-1000")
    policy = make_policy("rhc")
    seen: dict[str, StateView] = {}
    decide = policy.decide

    def keep(state: StateView, events: Any) -> Any:
        seen["state"] = state
        return decide(state, events)

    policy.decide = keep  # type: ignore[method-assign]
    rate = 5000 / 60 * vehicles / 1000
    t0 = time.perf_counter()
    res = simulate(inst.network, inst.make_fleet(seed, vehicles=vehicles),
                   inst.make_requests(seed, rate_per_min=rate, until_s=at + 600.0), policy, Objective(),
                   stop=StopRule(end_time=at, warmup=0.0), seed=seed)
    return seen["state"], policy, time.perf_counter() - t0, res.decisions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=1000)
    ap.add_argument("--at", type=float, default=900.0, help="simulated seconds before the state is taken")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--number", type=int, default=40, help="timeit repetitions per step")
    args = ap.parse_args()
    st, policy, wall, d = capture(args.vehicles, args.at, args.seed)
    full = d["kind"] == "full"
    print(f"run to {args.at:g} s: wall {wall:.1f} s, of it in decide() {d['wall_s'].sum():.1f} s; {len(d)} decisions "
          f"(full {int(full.sum())}, mean {d['wall_s'][full].mean() * 1e3:.2f} ms; "
          f"threshold {int((~full).sum())}, mean {d['wall_s'][~full].mean() * 1e3:.2f} ms)")
    obj = Objective()
    ctx = make_context(st, CHOSEN, obj)
    H = planning_horizon(ctx)
    need = np.flatnonzero((ctx.load > 0) | (ctx.can_pick & (ctx.n_waiting > 0)))
    pts = fast.horizon_point_arrays(ctx, H, need)
    sp, _ = build_subproblem(st, CHOSEN, obj)
    act = fast.active_pairs(ctx, H, sticky=CHOSEN.sticky_target, own_drop=CHOSEN.loaded_never_idle)
    ranks, _ = priority_ranks(ctx, CHOSEN.b, CHOSEN.gamma)
    owner = future_owner(ctx, ranks)
    pv, pk, pr = act.vehicle, act.kind, act.row
    futures = fast.future_lists(ctx, owner, np.unique(pv))
    walk = np.array([c for c in range(len(pv)) if any(h != (int(pk[c]), int(pr[c])) for h in futures[int(pv[c])])],
                    dtype=np.int64)
    policy._objective = obj
    print(f"state at t = {st.time:.1f} s: {ctx.n_vehicles} vehicles, {ctx.n_waiting} waiting, "
          f"{len(ctx.onb_id)} on board, {sp.n_pairs} pairs, {len(pts[0])} horizon points, "
          f"{len(walk)} walked pairs, H_k = {H:.3f} s")

    def row(name: str, f: Callable[[], object]) -> None:
        print(f"{name:34s} {timeit.timeit(f, number=args.number) / args.number * 1e3:8.3f} ms")

    solver = AssignmentSolver()
    row("RHCPolicy._full (build + solve)", lambda: policy._full(st, obj, trigger="profile"))
    row("make_context", lambda: make_context(st, CHOSEN, obj))
    row("build_fast", lambda: fast.build_fast(ctx, CHOSEN))
    row("  active_pairs", lambda: fast.active_pairs(ctx, H, sticky=True, own_drop=True))
    row("    horizon points", lambda: fast.horizon_point_arrays(ctx, H, need))
    row("    V-bar at the points", lambda: fast.score_points(ctx, H, pts, fast.PairCodes(ctx)))
    row("  priority ranks + cascade", lambda: future_owner(ctx, priority_ranks(ctx, CHOSEN.b, CHOSEN.gamma)[0]))
    if len(walk):
        row("  walk_routes", lambda: fast.walk_routes(ctx, pv[walk], pk[walk], pr[walk], sp.tau[walk], futures))
    row("  Subproblem (validation)", lambda: Subproblem(
        vehicles=sp.vehicles, pair_vehicle=sp.pair_vehicle, pair_kind=sp.pair_kind,
        pair_passenger=sp.pair_passenger, r=sp.r, F=sp.F, tau=sp.tau, idle=sp.idle))
    row("solve (assignment)", lambda: solver.solve(sp))
    if st.waiting:
        row("threshold epoch", lambda: policy._threshold(st, [max(st.waiting)]))


if __name__ == "__main__":
    main()
