"""``rsopt crosscheck``: every subproblem solver on the same subproblems from simulated states.

Subproblems are captured from RHC runs of an instance (a recording wrapper around the fast solver sees
every full solve's :class:`~rsopt.solvers.subproblem.Subproblem`), sampled, and then solved by every
registered solver with ``lexmin=True``. Each case must give equal optimal values (relative ``1e-7``)
and the same lexicographic-minimum decision in every solver. Subproblems larger than the enumeration
limit are counted and compared among the other solvers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rsopt import instances
from rsopt.core.errors import InputError
from rsopt.core.model import Objective
from rsopt.core.params import as_dict, configure
from rsopt.core.records import StopRule
from rsopt.core.status import SolveStatus
from rsopt.engines.builtin import simulate
from rsopt.solvers.random_subproblems import save_cases
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.rhc import PRESETS, RHCParams, RHCPolicy, preset
from rsopt.solvers.subproblem import RewardMode, Solution, Subproblem, SubproblemSolver, SubproblemTooLarge

VALUE_RTOL = 1e-7


class RecordingSolver:
    """Solves with ``inner`` and keeps every subproblem it was given that has at least one pair."""

    def __init__(self, inner: SubproblemSolver) -> None:
        self.inner = inner
        self.name = f"record-{inner.name}"
        self.seen: list[Subproblem] = []
        self.trivial = 0

    def solve(self, problem: Subproblem, *, lexmin: bool = False) -> Solution:
        if problem.n_pairs:
            self.seen.append(problem)
        else:
            self.trivial += 1
        return self.inner.solve(problem, lexmin=lexmin)


def capture(
    instance: Any, n: int, seed: int, *, vehicles: int | None = None, max_runs: int = 50,
    params: RHCParams | None = None,
) -> tuple[list[Subproblem], dict[str, Any]]:
    """Run RHC on ``instance`` with seeds ``seed, seed+1, ...`` until ``n`` non-trivial subproblems were
    seen, then sample ``n`` of them (seeded). ``params`` are the controller's (default: the literal
    preset ``RHCParams()``). Returns the sample and where it came from."""
    params = RHCParams() if params is None else params
    if n < 1:
        raise InputError(f"--cases {n} is not >= 1")
    pool: list[Subproblem] = []
    runs, trivial = 0, 0
    fast = load_solvers()["fast"]()
    while len(pool) < n and runs < max_runs:
        rec = RecordingSolver(fast)
        s = seed + runs
        stop = StopRule(end_time=instance.end_time_s, deliveries=instance.deliveries, warmup=instance.warmup_s)
        until = stop.end_time if stop.end_time is not None else stop.warmup + 4 * 3600.0
        simulate(instance.network, instance.make_fleet(s, vehicles=vehicles),
                 instance.make_requests(s, until_s=until), RHCPolicy(params, solver=rec), Objective(),
                 stop=stop, seed=s)
        pool.extend(rec.seen)
        trivial += rec.trivial
        runs += 1
    if not pool:
        raise InputError(f"instance {instance.name!r}: RHC runs produced no subproblem with a pair")
    rng = np.random.default_rng([seed, 7])
    pick = np.sort(rng.choice(len(pool), size=min(n, len(pool)), replace=False))
    return [pool[k] for k in pick], {"runs": runs, "pool": len(pool), "trivial_skipped": trivial}


@dataclass
class SolverTally:
    solved: int = 0
    too_large: int = 0
    mismatches: int = 0
    times_ms: list[float] = field(default_factory=list)


def same_decision(a: Solution, b: Solution) -> bool:
    return bool(np.array_equal(a.choice, b.choice))


def same_value(a: float, b: float) -> bool:
    return abs(a - b) <= VALUE_RTOL * max(1.0, abs(b))


def crosscheck(
    cases: list[Subproblem], modes: list[RewardMode], solvers: dict[str, Callable[[], SubproblemSolver]]
) -> dict[str, Any]:
    """Solve every case in every mode with every solver; count mismatches against the first solver that
    solved the case (enumeration when it is within its limit)."""
    built = {name: factory() for name, factory in sorted(solvers.items(), key=lambda kv: kv[0] != "enum")}
    tallies = {(m, name): SolverTally() for m in modes for name in built}
    max_gap = 0.0
    examples: list[str] = []
    for mode in modes:
        for k, base in enumerate(cases):
            sp = base if base.reward_mode is mode else dataclasses.replace(base, reward_mode=mode)
            ref: Solution | None = None
            ref_name = ""
            for name, solver in built.items():
                tally = tallies[(mode, name)]
                t0 = time.perf_counter()
                try:
                    sol = solver.solve(sp, lexmin=True)
                except SubproblemTooLarge:
                    tally.too_large += 1
                    continue
                tally.times_ms.append((time.perf_counter() - t0) * 1e3)
                tally.solved += 1
                ok = sol.status is SolveStatus.OPTIMAL and same_value(sol.value, sp.value(sol.choice))
                if ref is None:
                    ref, ref_name = sol, name
                else:
                    max_gap = max(max_gap, abs(sol.value - ref.value))
                    ok = ok and same_value(sol.value, ref.value) and same_decision(sol, ref)
                if not ok:
                    tally.mismatches += 1
                    if len(examples) < 5:
                        examples.append(f"{mode.value} case {k}: {name} {sol.value:.12g} {sol.choice.tolist()} "
                                        f"vs {ref_name} {ref.value:.12g} {ref.choice.tolist()}")
    return {"tallies": tallies, "max_abs_gap": max_gap, "examples": examples, "solvers": list(built)}


def _pct(x: list[float], q: float) -> float | None:
    return float(np.percentile(x, q)) if x else None


def cmd_crosscheck(args: argparse.Namespace) -> int:
    # Every option is checked before the first run: a bad one is refused in a moment, not after minutes.
    if args.cases < 1:
        raise InputError(f"--cases {args.cases} is not >= 1")
    if args.vehicles is not None and args.vehicles < 1:
        raise InputError(f"--vehicles {args.vehicles}: an impossible fleet (at least one vehicle is needed)")
    if args.seed < 0:  # as `rsopt run --seed` refuses it, before any simulation
        raise InputError(f"--seed {args.seed} is not an integer >= 0")
    if args.save_max_joint < 1:
        raise InputError(f"--save-max-joint {args.save_max_joint} is not >= 1")
    inst = instances.get(args.instance)
    params = crosscheck_params(args.preset, args.params)
    save = _save_path(args.save) if args.save else None
    modes = [RewardMode(args.reward_mode)] if args.reward_mode else [RewardMode.R2, RewardMode.R1]
    t0 = time.perf_counter()
    cases, origin = capture(inst, args.cases, args.seed, vehicles=args.vehicles, params=params)
    capture_s = time.perf_counter() - t0
    if save is not None:
        small = [c for c in cases if c.joint_choices <= args.save_max_joint]
        try:
            save_cases(save, [dataclasses.replace(c, reward_mode=m) for m in modes for c in small])
        except OSError as exc:
            raise InputError(f"--save {str(save)!r}: cannot write ({exc.strerror})") from None
        print(f"saved {len(small)} subproblems x {len(modes)} mode(s) to {save}")
    res = crosscheck(cases, modes, dict(load_solvers()))
    sizes = np.array([c.n_vehicles for c in cases]), np.array([c.n_pairs for c in cases])
    joint = np.array([float(min(c.joint_choices, 10**300)) for c in cases])
    changed = {k: v for k, v in as_dict(params).items() if v != as_dict(RHCParams())[k]}
    print(f"RHC preset {args.preset}" + (f", params {args.params}" if args.params else "")
          + f" (differs from the literal readings in: {', '.join(sorted(changed)) or 'nothing'})")
    print(f"{len(cases)} subproblems from {origin['runs']} RHC run(s) of {inst.name} (pool {origin['pool']}, "
          f"{origin['trivial_skipped']} without pairs skipped; capture {capture_s:.1f} s); "
          f"vehicles {sizes[0].min()}-{sizes[0].max()}, pairs {sizes[1].min()}-{sizes[1].max()}, "
          f"joint choices median {np.median(joint):.3g}, max {joint.max():.3g}")
    print(f"{'mode':<5} {'solver':<8} {'solved':>7} {'too large':>9} {'mismatch':>8} {'median ms':>10} {'p95 ms':>8}")
    out_solvers: dict[str, Any] = {}
    mismatches = 0
    for (mode, name), t in res["tallies"].items():
        mismatches += t.mismatches
        med, p95 = _pct(t.times_ms, 50), _pct(t.times_ms, 95)
        print(f"{mode.value:<5} {name:<8} {t.solved:>7} {t.too_large:>9} {t.mismatches:>8} "
              f"{med if med is not None else math.nan:>10.3f} {p95 if p95 is not None else math.nan:>8.3f}")
        out_solvers[f"{name}_{mode.value}"] = {"solved": t.solved, "too_large": t.too_large,
                                               "mismatches": t.mismatches, "median_ms": med, "p95_ms": p95}
    for line in res["examples"]:
        print(f"mismatch: {line}")
    summary = {
        "instance": inst.name, "seed": args.seed, "preset": args.preset, "params": as_dict(params),
        "cases": len(cases), "modes": [m.value for m in modes],
        "loaded_never_idle_cases": int(sum(not c.all_idle_allowed for c in cases)),
        "mismatches": mismatches, "max_abs_gap": res["max_abs_gap"], "solvers": out_solvers,
    }
    print(json.dumps(summary))
    return 1 if mismatches else 0


def crosscheck_params(preset_name: str, text: str | None) -> RHCParams:
    """The preset's parameters with ``name=value[+name=value...]`` overrides on top (typed by field)."""
    base = preset(preset_name)
    overrides: dict[str, str] = {}
    for part in (text or "").split("+"):
        if not part.strip():
            continue
        key, eq, value = part.partition("=")
        if not eq or not key.strip() or not value.strip():
            raise InputError(f"--params {text!r}: {part!r} is not name=value")
        overrides[key.strip()] = value.strip()
    return configure(RHCParams, overrides, method=preset_name, base=base)


def _save_path(arg: str) -> Path:
    """The ``.npz`` file ``--save`` will write, checked before any simulation time is spent."""
    path = Path(arg)
    if path.suffix != ".npz":
        raise InputError(f"--save {arg!r}: give a file name ending in .npz")
    if path.is_dir() or not path.parent.is_dir():
        raise InputError(f"--save {arg!r}: " + ("a folder" if path.is_dir() else "its folder does not exist"))
    return path


def register(sub: Any) -> None:
    """Add ``rsopt crosscheck`` to the CLI (entry point ``rsopt.commands``)."""
    p = sub.add_parser("crosscheck", help="solve RHC subproblems from simulated states with every solver")
    p.add_argument("--cases", type=int, default=1000, help="number of subproblems to sample")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--instance", default="nyc-10x10")
    p.add_argument("--reward-mode", choices=["r1", "r2"], help="one mode (default: both)")
    p.add_argument("--vehicles", type=int, help="fleet size of the runs the states come from")
    p.add_argument("--preset", choices=sorted(PRESETS), default="rhc-paper",
                   help="RHC readings of the runs the states come from (default: rhc-paper, the literal ones)")
    p.add_argument("--params", help="RHC parameter overrides on top of the preset: name=value[+name=value...]")
    p.add_argument("--save", help="also write the sampled subproblems to this .npz file (test cases)")
    p.add_argument("--save-max-joint", type=int, default=200_000,
                   help="with --save: keep only subproblems with at most this many joint choices")
    p.set_defaults(func=cmd_crosscheck)
