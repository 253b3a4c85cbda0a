"""The ``rsopt`` command: thin argparse over the library.

Bad input ends with one line on stderr, ``rsopt: error: ...``, and exit code 2. Subcommands that need
packages outside the core (``rsopt crosscheck`` from ``solvers``) are added through the entry-point
group ``rsopt.commands``: each entry is a function ``register(subparsers)`` that adds its parser and
sets ``func`` on it.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from dataclasses import replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from rsopt.errors import InputError, PolicyError
from rsopt.methods import method_names
from rsopt.model import Objective


def _instances_module() -> Any:
    import instances

    return instances


def _load_instance(args: argparse.Namespace) -> Any:
    inst = _instances_module()
    if args.network and args.instance:
        raise InputError("give either --instance or --network, not both")
    if args.network:
        return inst.custom(args.network, args.trips, vehicles=args.vehicles or 8, capacity=args.capacity or 4,
                           rate_per_min=args.rate)
    if args.trips:
        raise InputError("--trips needs --network (the map the trips are matched to)")
    if not args.instance:
        raise InputError("give --instance NAME (see `rsopt instances`) or --network FILE")
    return inst.get(args.instance)


def cmd_instances(args: argparse.Namespace) -> int:
    inst = _instances_module()
    rows = [inst.get(name).summary() for name in inst.names()]
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    header = f"{'name':<14} {'junctions':>9} {'edges':>6} {'diameter_m':>10} {'vehicles':>8}  demand"
    print(header)
    for r in rows:
        print(f"{r['name']:<14} {r['junctions']:>9} {r['edges']:>6} {r['diameter_m']:>10.0f} "
              f"{r.get('vehicles', ''):>8}  {r['demand']} ({r['rate_per_min']:.1f}/min)")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from rsopt.methods import parse_variant
    from rsopt.runner import RunOptions, load_engine, prepare_out, run, write_run

    # Cheap checks first: no map is converted and no minute simulated for a run that cannot be written.
    if not 0.0 <= args.omega <= 1.0:
        raise InputError(f"--omega {args.omega} is not in [0, 1]")
    objective = Objective(omega=args.omega)
    opts = RunOptions(
        vehicles=args.vehicles, capacity=args.capacity, rate_per_min=args.rate, end_time_s=args.end_time,
        deliveries=args.deliveries, warmup_s=args.warmup, speed_factor_sigma=args.speed_factor_sigma,
        check=args.check, engine=args.engine, engine_options=_engine_options(args),
    )
    variant = parse_variant(args.method)
    load_engine(opts.engine)
    if not args.out.strip():
        raise InputError("--out is empty: give a folder for the run files")
    prepare_out(Path(args.out))
    instance = _load_instance(args)
    from rsopt.progress import RunProgress
    from rsopt.runner import stop_rule

    stop = stop_rule(instance, opts)
    progress = RunProgress(label=f"{variant.label} on {instance.name}, seed {args.seed}", end_time=stop.end_time,
                           deliveries=stop.deliveries, enabled=not args.quiet)
    try:
        result = run(instance, variant.method, seed=args.seed, objective=objective, opts=opts,
                     overrides=dict(variant.overrides), monitor=progress)
    finally:
        progress.close()
    summary = write_run(Path(args.out), result, instance=instance, method=variant.label, objective=objective,
                        opts=opts, write_events=args.events)
    w, y = summary["W_min"]["mean"], summary["Y_min"]["mean"]
    ws = summary["WS"]
    print(f"{args.method} on {instance.name}, seed {args.seed}, omega {args.omega}: {summary['end_reason']}; "
          f"measured {summary['measured']}, delivered {summary['delivered']}, "
          f"waiting {summary['waiting_at_end']}")
    if ws is not None:
        print(f"W {w:.2f} min  Y {y:.2f} min  WS {ws:.4f}  occupancy "
              f"{summary['occupancy']['occupied_time_avg'] or 0:.2f}  decisions {summary['decisions']} "
              f"(mean {summary['wall']['decision_mean_ms'] or 0:.2f} ms)")
    for note in summary["notes"]:
        print(f"note: {note}")
    print(f"wrote {Path(args.out) / 'passengers.csv'}, decisions.csv, summary.json")
    return 130 if result.end_reason == "interrupted" else 0


def _experiment_from_args(args: argparse.Namespace) -> Any:
    from rsopt.compare import Experiment, load_experiment, parse_floats, parse_seeds
    from rsopt.methods import parse_variants
    from rsopt.runner import RunOptions

    given = [f"--{k.replace('_', '-')}" for k in ("instance", "methods", "seeds") if getattr(args, k)]
    if args.config:
        if given:
            raise InputError(f"--config gives the experiment: drop {', '.join(given)} (or drop --config)")
        exp = load_experiment(args.config)
        if args.run_timeout is not None:
            exp = replace(exp, run_timeout=args.run_timeout)
        if args.baseline is not None:
            exp = replace(exp, baseline=args.baseline or None)
        return exp
    missing = [f for f in ("--instance", "--methods", "--seeds") if f not in given]
    if missing:
        raise InputError(f"give {', '.join(missing)} (or an experiment file with --config)")
    timeout = args.run_timeout if args.run_timeout is not None else 1800.0
    if not timeout > 0:
        raise InputError(f"--run-timeout {timeout:g} is not a positive number of seconds")
    opts = RunOptions(
        vehicles=args.vehicles, capacity=args.capacity, rate_per_min=args.rate, end_time_s=args.end_time,
        deliveries=args.deliveries, warmup_s=args.warmup, speed_factor_sigma=args.speed_factor_sigma,
        check=args.check, engine=args.engine, engine_options=_engine_options(args),
    )
    inst = _instances_module()
    names = [x.strip() for x in args.instance.split(",")]
    for n in names:
        inst.get(n)  # an unknown name is one line now, not a failed row per run
    return Experiment(
        instances=tuple(names), variants=tuple(parse_variants(args.methods)),
        seeds=tuple(parse_seeds(args.seeds)),
        omegas=tuple(parse_floats(args.omega, flag="--omega", lo=0.0, hi=1.0)), options=opts,
        baseline=(args.baseline if args.baseline is not None else "gh") or None, run_timeout=timeout,
    )


def cmd_compare(args: argparse.Namespace) -> int:
    from rsopt.compare import console_table, sweep

    exp = _experiment_from_args(args)
    if not args.out.strip():
        raise InputError("--out is empty: give a folder for the comparison")
    command = "rsopt " + " ".join(shlex.quote(a) for a in (args.argv or []))
    runs, code = sweep(exp, Path(args.out), workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                       force=args.force, command=command, progress=not args.quiet)
    if len(runs):
        print(console_table(runs, exp.baseline))
    print(f"wrote {Path(args.out) / 'report.md'}, runs.csv, passengers.csv, figures/")
    if code:
        print(f"rsopt: stopped; {int(runs['status'].notna().sum())} finished runs kept: add --resume to finish",
              file=sys.stderr)
    return code


def cmd_reproduce(args: argparse.Namespace) -> int:
    from rsopt.compare import console_table, parse_seeds, sweep
    from rsopt.reproduce import paper_report, plan

    seeds = tuple(parse_seeds(args.seeds)) if args.seeds else None
    exp = plan(args.quick, seeds)
    if not args.out.strip():
        raise InputError("--out is empty: give a folder for the reproduction")
    command = "rsopt " + " ".join(shlex.quote(a) for a in (args.argv or []))
    runs, code = sweep(exp, Path(args.out), workers=args.workers, resume=args.resume, force=args.force,
                       command=command, progress=not args.quiet,
                       preface=lambda r: paper_report(r, args.quick))
    if len(runs):
        print(console_table(runs, exp.baseline))
    print(f"wrote {Path(args.out) / 'report.md'} (the paper's tables beside ours, each claim checked), runs.csv")
    return code


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """The options a run and a comparison share: fleet, demand, stop rule, engine."""
    p.add_argument("--vehicles", type=int, help="fleet size (default: the instance's)")
    p.add_argument("--capacity", type=int, help="seats per vehicle (default: the instance's)")
    p.add_argument("--rate", type=float, help="requests per minute (TLC demand: resample at this rate)")
    p.add_argument("--end-time", type=float, help="stop after this many simulated seconds")
    p.add_argument("--deliveries", type=int, help="stop after this many measured deliveries")
    p.add_argument("--warmup", type=float, help="seconds before measurement starts")
    p.add_argument("--speed-factor-sigma", type=float, default=0.0,
                   help="per-edge speed factor N(1, sigma) clipped to [0.8, 1.2] (default 0: free flow)")
    p.add_argument("--engine", default="builtin", help="what moves the vehicles: builtin (default) or sumo")
    # Engine settings (docs/sumo.md): passed to the engine as RunOptions.engine_options.
    p.add_argument("--engine-option", action="append", default=[], metavar="NAME=VALUE",
                   help="an engine setting, repeatable (sumo: step_s, pickup_dwell_s, dropoff_dwell_s, turns, "
                        "max_steps, keep_dir)")
    p.add_argument("--check", action="store_true", help="assert the simulation invariants at every event")
def _engine_options(args: argparse.Namespace) -> tuple[tuple[str, str], ...]:
    """``--engine-option NAME=VALUE`` pairs, with ``--sumo-gui`` and ``--sumo-fcd`` as two of them."""
    out = []
    for item in args.engine_option:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise InputError(f"--engine-option {item!r} is not NAME=VALUE")
        out.append((name.strip(), value.strip()))
    gui, fcd = getattr(args, "sumo_gui", False), getattr(args, "sumo_fcd", None)
    if gui:
        out.append(("gui", "true"))
    if fcd:
        out.append(("fcd", fcd))
    if (gui or fcd) and args.engine != "sumo":
        raise InputError("--sumo-gui and --sumo-fcd need --engine sumo")
    return tuple(out)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rsopt", description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("instances", help="list the shipped instances")
    p.add_argument("--json", action="store_true", help="print a JSON list of objects")
    p.set_defaults(func=cmd_instances)

    p = sub.add_parser("run", help="simulate one method on one instance and write the run files")
    p.add_argument("--instance", help="a shipped instance (see `rsopt instances`)")
    p.add_argument("--network", help="your own SUMO (.net.xml[.gz]) or OpenStreetMap (.osm[.xml][.gz]) file")
    p.add_argument("--trips", help="your own TLC-style trip CSV, matched to --network")
    p.add_argument("--method", required=True,
                   help=f"one of: {', '.join(method_names())}; parameters as METHOD:name=value[+name=value]")
    p.add_argument("--seed", type=int, default=1, help="seed of the demand, the fleet and any noise (default 1)")
    p.add_argument("--omega", type=float, default=0.5,
                   help="weight of waiting against travel time, in [0, 1] (default 0.5)")
    p.add_argument("--out", required=True, help="folder for passengers.csv, decisions.csv, summary.json")
    _add_run_options(p)
    p.add_argument("--events", action="store_true", help="also write the full event log events.csv")
    p.add_argument("--quiet", action="store_true", help="no progress bar or progress lines on stderr")
    p.add_argument("--sumo-gui", action="store_true", help="watch the run in sumo-gui (with --engine sumo)")
    p.add_argument("--sumo-fcd", metavar="FILE", help="write SUMO's FCD trajectories to FILE for replay")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="run several methods on the same instances and seeds, and compare them",
                       description="Run every combination of instance, method variant, seed and omega; write "
                       "runs.csv, passengers.csv, report.md and figures/ (docs/compare.md).")
    p.add_argument("--instance", help="shipped instance names, comma-separated")
    p.add_argument("--methods", help="method variants, comma-separated: METHOD[:name=value[+name=value]]")
    p.add_argument("--seeds", help="seeds: a list 1,2,3 or a range 1-10 (or both: 1-5,9)")
    p.add_argument("--omega", default="0.5", help="omega values, comma-separated (default 0.5)")
    p.add_argument("--config", help="a TOML experiment file instead of --instance/--methods/--seeds")
    p.add_argument("--baseline", help="the variant every method is compared with, seed by seed (default gh; "
                   "'' for none)")
    p.add_argument("--out", required=True, help="folder of the comparison")
    _add_run_options(p)
    p.add_argument("--workers", type=int, help="parallel runs on this machine (default: the number of cores)")
    p.add_argument("--scheduler", help="address of a Dask distributed scheduler to run on instead")
    p.add_argument("--run-timeout", type=float, help="wall seconds after which a run is stopped and marked "
                   "(default 1800)")
    p.add_argument("--resume", action="store_true", help="finish a comparison in --out, skipping finished runs")
    p.add_argument("--force", action="store_true", help="start again in an --out that holds a comparison")
    p.add_argument("--quiet", action="store_true", help="no progress bar or progress lines on stderr")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("reproduce", help="the paper's experiment grid (T1-T10) with its numbers beside ours",
                       description="Run the paper's settings (spec §6) on the shipped instances and write a "
                       "report with the paper's numbers and ours side by side, every claim checked.")
    p.add_argument("--quick", action="store_true", help="a reduced grid (1 seed, shorter NYC runs): ~10 min")
    p.add_argument("--seeds", help="seeds (default 1-3, or 1 with --quick)")
    p.add_argument("--out", default="runs/reproduce", help="folder of the reproduction (default runs/reproduce)")
    p.add_argument("--workers", type=int, help="parallel runs (default: the number of cores)")
    p.add_argument("--resume", action="store_true", help="finish a reproduction in --out")
    p.add_argument("--force", action="store_true", help="start again in an --out that holds one")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_reproduce)

    for ep in sorted(entry_points(group="rsopt.commands"), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return int(args.func(args))
    except InputError as exc:
        print(f"rsopt: error: {exc}", file=sys.stderr)
        return 2
    except PolicyError as exc:
        print(f"rsopt: policy error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("rsopt: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away (`rsopt ... | head`): not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
