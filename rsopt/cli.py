"""The ``rsopt`` command: thin argparse over the library.

Bad input ends with one line on stderr, ``rsopt: error: ...``, and exit code 2: the library's
:class:`~rsopt.core.errors.InputError` names its parameters (``vehicles 0: ...``) and :func:`main` calls
them by their flags (``--vehicles 0: ...``). Signals and exit codes are decided here too, not in the
library: SIGTERM stops a run or a sweep as Ctrl-C does (143 and 130). Subcommands that need packages
outside the core (``rsopt crosscheck`` from ``solvers``) are added through the entry-point group
``rsopt.commands``: each entry is a function ``register(subparsers)`` that adds its parser and sets
``func`` on it.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import fields, replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rsopt.cli_check import register as register_check_method
from rsopt.cli_replay import register as register_replay
from rsopt.core.errors import InputError, PolicyError, RunStopped
from rsopt.core.instances import custom_instance, get_instance, instance_names
from rsopt.core.methods import method_names
from rsopt.core.model import Objective
from rsopt.core.records import EndKind, EndReason
from rsopt.engines.base import MEASURES, RunOptions, load_engine
from rsopt.experiment.spec import OPTION_FLAGS, READING_DEFAULTS, Experiment, InstanceRef, check_baseline, parse_seeds

if TYPE_CHECKING:
    import pandas as pd

    from rsopt.experiment.sweep import Preface


def _load_instance(args: argparse.Namespace) -> Any:
    if args.network and args.instance:
        raise InputError("give either --instance or --network, not both")
    reading = _trips_reading(args)
    if args.network:
        return custom_instance(args.network, args.trips, vehicles=args.vehicles or 8, capacity=args.capacity or 4,
                               rate_per_min=args.rate, **({"zones": args.zones} if args.zones else {}),
                               **({k: v for k, v in reading.items() if args.trips}))
    if args.trips:
        raise InputError("--trips needs --network (the map the trips are matched to)")
    if not args.instance:
        raise InputError("give --instance NAME (see `rsopt instances`) or --network FILE")
    return get_instance(args.instance)


def cmd_instances(args: argparse.Namespace) -> int:
    rows = [get_instance(name).summary() for name in instance_names()]
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 0
    header = f"{'name':<14} {'junctions':>9} {'edges':>6} {'diameter_m':>10} {'vehicles':>8}  demand"
    print(header)
    for r in rows:
        print(f"{r['name']:<14} {r['junctions']:>9} {r['edges']:>6} {r['diameter_m']:>10.0f} "
              f"{r.get('vehicles', ''):>8}  {r['demand']} ({r['rate_per_min']:.1f}/min)")
    return 0


def _run_options(args: argparse.Namespace) -> RunOptions:
    """The run options of the flags ``rsopt run`` and ``rsopt compare`` share."""
    return RunOptions(
        vehicles=args.vehicles, capacity=args.capacity, rate_per_min=args.rate, end_time_s=args.end_time,
        deliveries=args.deliveries, warmup_s=args.warmup, speed_factor_sigma=args.speed_factor_sigma,
        check=args.check, engine=args.engine, engine_options=_engine_options(args),
        measure=args.measure, window_s=args.window, drain_s=args.drain, travel_times=args.travel_times,
        max_wait_s=args.max_wait, max_delay_s=args.max_delay,
    )


def cmd_calibrate(args: argparse.Namespace) -> int:
    from rsopt.core.methods import make_policy, parse_variant
    from rsopt.core.traveltimes import MIN_BIN_S
    from rsopt.engines.base import MAX_END_TIME_S, stop_rule
    from rsopt.experiment.calibrate import calibrate, check_times_out, write_calibration

    # Every check before the progress line and the runs: a bad flag costs no run, and no run is lost to it.

    if not args.out.strip():
        raise InputError("--out is empty: give a CSV file for the times")
    out = Path(args.out)
    if out.is_dir():
        raise InputError(f"--out {args.out!r} is a folder: give a CSV file for the times")
    check_times_out(out)
    if not 0.0 <= args.omega <= 1.0:
        raise InputError(f"--omega {args.omega:g} is not in [0, 1]")
    if not (math.isfinite(args.bin) and MIN_BIN_S <= args.bin <= MAX_END_TIME_S):
        raise InputError(f"--bin {args.bin:g} is not a number of seconds in [{MIN_BIN_S:g}, {MAX_END_TIME_S:g}]")
    variant = parse_variant(args.method)
    make_policy(variant.method, dict(variant.overrides))  # a bad method or parameter, before any work
    opts = _run_options(args)
    load_engine(opts.engine).check(opts)
    instance = _load_instance(args)
    stop_rule(instance, opts)
    seeds = parse_seeds(args.seeds)
    print(f"rsopt: calibrating {instance.name} with {args.method} in engine {opts.engine}, seeds {args.seeds}",
          file=sys.stderr)
    cal = calibrate(instance, args.method, seeds=seeds, omega=args.omega, opts=opts, bin_s=args.bin)
    write_calibration(out, cal)
    print(f"{instance.name}: {cal.describe()}")
    print(f"wrote {out}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from rsopt.core.methods import make_policy, parse_variant
    from rsopt.engines.base import stop_rule
    from rsopt.experiment.files import check_out, prepare_out
    from rsopt.experiment.progress import RunProgress
    from rsopt.experiment.runner import run_policy, write_run

    # Every check comes before anything is created: bad input leaves the disk as it was.
    if not 0.0 <= args.omega <= 1.0:
        raise InputError(f"--omega {args.omega} is not in [0, 1]")
    if args.seed < 0:
        raise InputError(f"--seed {args.seed} is not an integer >= 0")
    objective = Objective(omega=args.omega)
    opts = _run_options(args)
    variant = parse_variant(args.method)
    # Built once, here, so that a bad parameter or engine is refused before any work; the run uses them.
    policy = make_policy(variant.method, dict(variant.overrides))
    engine = load_engine(opts.engine)
    engine.check(opts)  # the engine's own settings, before the settings line is echoed
    if not args.out.strip():
        raise InputError("--out is empty: give a folder for the run files")
    out = Path(args.out)
    check_out(out, kind="run", force=args.force)
    instance = _load_instance(args)
    stop = stop_rule(instance, opts)
    engine.check_inputs(instance, opts)  # its travel-time files, before the settings line
    for line in _demand_lines(instance, opts):
        print(f"rsopt: {line}", file=sys.stderr)
    print(f"rsopt: {_settings_line(instance, opts, stop, args)}", file=sys.stderr)

    created = prepare_out(out)
    progress = RunProgress(label=f"{variant.label} on {instance.name}, seed {args.seed}",
                           end_time=stop.limit if stop.cohort_rule else stop.end_time,
                           deliveries=stop.deliveries, enabled=not args.quiet)
    term = _Sigterm(lambda: RunStopped(_SIGTERM_REASON))  # the simulator keeps what it simulated
    try:
        with term.raising():
            result = run_policy(instance, policy, engine, seed=args.seed, objective=objective, opts=opts,
                                stop=stop, monitor=progress)
    except BaseException:
        if created is not None:  # nothing was written: leave no folder of ours behind
            shutil.rmtree(created, ignore_errors=True)
        raise
    finally:
        progress.close()
    with term.deferred():  # SIGTERM and Ctrl-C now wait until the run files are written, all of them
        summary = write_run(out, result, instance=instance, method=variant.label, objective=objective,
                            opts=opts, write_events=args.events, write_trace=args.trace)
    w, y = summary["W_min"]["mean"], summary["Y_min"]["mean"]
    ws = summary["WS"]
    cohort = summary.get("cohort")
    sample = (f"measured {summary['measured']} (delivered after the warm-up: the metrics' sample)" if cohort is None
              else f"measured {summary['measured']} (the cohort's delivered passengers: W, Y and WS average them)")
    print(f"{args.method} on {instance.name}, seed {args.seed}, omega {args.omega}: {summary['end_reason']}; "
          f"{sample}, "
          f"delivered {summary['delivered']} (in all), waiting {summary['waiting_at_end']} (not picked up at the end)")
    if ws is not None:
        print(f"W {w:.2f} min  Y {y:.2f} min  WS {ws:.4f}  occupancy "
              f"{summary['occupancy']['occupied_time_avg'] or 0:.2f}  decisions {summary['decisions']} "
              f"(mean {summary['wall']['decision_mean_ms'] or 0:.2f} ms)")
    if cohort is not None and cohort["size"] and cohort["wait_min"] is not None:
        print(f"cohort {cohort['size']} passengers (requested in [{cohort['window_s'][0]:g}, "
              f"{cohort['window_s'][1]:g}) s), {cohort['unserved']} not delivered at the end: "
              f"W {cohort['wait_min']:.2f} min  Y {cohort['travel_min']:.2f} min  WS {cohort['weighted_sum']:.4f}"
              + (" (lower bounds)" if cohort["unserved"] else "")
              + (f", of the {cohort['size'] - cohort['rejected']} not rejected" if cohort.get("rejected") else ""))
    service = summary.get("service")
    if service is not None:
        rate = "-" if service["service_rate"] is None else f"{100 * service['service_rate']:.1f}%"
        print(f"service: {service['served']} of {service['size']} served ({rate}, {service['base']}); rejected "
              f"{service['rejected_by_method']} by the method, {service['rejected_at_deadline']} at the deadline; "
              f"{service['late_dropoffs']} late drop-offs")
    for note in summary["notes"]:
        print(f"note: {note}")
    print(f"wrote {out / 'passengers.csv'}, decisions.csv, summary.json")
    if result.end_reason.kind is EndKind.INTERRUPTED or term.interrupted:
        return 130
    if result.end_reason == EndReason(EndKind.STOPPED, cause=_SIGTERM_REASON) or term.received:
        return 143
    return 0


_SIGTERM_REASON = "SIGTERM"


class _Terminated(KeyboardInterrupt):
    """SIGTERM during a sweep, raised where SIGINT would be so that both stop a sweep the same way."""


class _Sigterm:
    """SIGTERM stops a command as Ctrl-C does, by an exception in the main thread (exit code 143).

    The one SIGTERM handler of ``rsopt run``, ``compare`` and ``reproduce``. ``raising()`` turns the
    signal into ``stop()`` (a run: :class:`RunStopped`, and the simulator keeps a partial run; a
    sweep: :class:`_Terminated`, and the sweep keeps its finished runs); ``deferred()`` only records
    it, and a Ctrl-C too (``interrupted``), so that the files being written are written whole.
    """

    def __init__(self, stop: Callable[[], BaseException]) -> None:
        self.stop = stop
        self.received = False
        self.interrupted = False
        self._defer = False

    def _handle(self, signum: int, frame: Any) -> None:
        self.received = True
        if not self._defer:
            raise self.stop()

    def _hold(self, signum: int, frame: Any) -> None:
        self.interrupted = True

    @contextmanager
    def _installed(self, defer: bool) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
            yield
            return
        old = signal.getsignal(signal.SIGTERM)
        self._defer = defer
        signal.signal(signal.SIGTERM, self._handle)
        # Ctrl-C is held only where it would interrupt (a caller may have it ignored, as a background job does).
        old_int = signal.getsignal(signal.SIGINT)
        hold = defer and old_int is signal.default_int_handler
        if hold:
            signal.signal(signal.SIGINT, self._hold)
        try:
            yield
        finally:
            signal.signal(signal.SIGTERM, old)
            if hold:
                signal.signal(signal.SIGINT, old_int)

    def raising(self) -> AbstractContextManager[None]:
        return self._installed(defer=False)

    def deferred(self) -> AbstractContextManager[None]:
        return self._installed(defer=True)


def _demand_lines(instance: Any, opts: Any) -> list[str]:
    """What reading the user's network and trips kept and dropped, and what is odd about the replay or the rate."""
    if not instance.name.startswith("custom:"):
        return []
    lines = []
    drops = instance.network.report
    if drops is not None and drops.dropped_edges:  # parts no vehicle could reach or leave, closed edges, ...
        lines.append(f"network {instance.network.name}: {drops.describe()}")
    report = instance.summary().get("demand_report") or {}
    if report.get("kind") != "tlc":
        return lines
    part = report.get("replay") or report.get("pairs")
    if part:
        dropped = ", ".join(f"{reason} {n}" for reason, n in part["dropped"].items() if n)
        lines.append(f"trips {part['source']}: kept {part['kept']} of {part['rows']} rows"
                     + (f"; dropped: {dropped}" if dropped else "; none dropped"))
    replay = report.get("replay")
    if replay and opts.rate_per_min is None:
        span, rate = float(replay["span_s"]), float(replay["measured_rate_per_min"])
        if span > 86400.0:
            lines.append(f"the trips span {span / 86400.0:.1f} days, replayed literally at {rate:.3g}/min: cut the "
                         "file to a window (a few hours), or pass --rate to resample the trips' pairs")
    elif opts.rate_per_min is not None:
        pairs = getattr(instance.demand_model, "pairs", None)
        try:
            real = pairs.measured_rate_per_min() if pairs is not None else None
        except InputError:
            real = None
        if real and not 0.1 <= opts.rate_per_min / real <= 10.0:
            lines.append(f"--rate {opts.rate_per_min:g}/min is {opts.rate_per_min / real:.3g} times the trips' "
                         f"real rate ({real:.3g}/min)")
    return lines


def _settings_line(instance: Any, opts: Any, stop: Any, args: argparse.Namespace) -> str:
    """One line with every setting that shapes the run, given or not."""
    vehicles = instance.vehicles if opts.vehicles is None else opts.vehicles
    capacity = instance.capacity if opts.capacity is None else opts.capacity
    rate = instance.rate_per_min if opts.rate_per_min is None else opts.rate_per_min
    if stop.cohort_rule:
        rule = (f"measure the cohort requesting in [{stop.warmup:g}, {stop.window_end:g}) s, stop when it is "
                f"delivered or at {stop.limit:g} s")
    elif stop.deliveries is not None:
        rule = f"stop after {stop.deliveries} measured deliveries"
        rule += f" or at {stop.end_time:g} s" if stop.end_time is not None else ""
    else:
        rule = f"stop at {stop.end_time:g} s"
    return (f"{args.method} on {instance.name}: {vehicles} vehicles x {capacity} seats, {rate:.3g} requests/min, "
            f"warm-up {stop.warmup:g} s, {rule}, seed {args.seed}, omega {args.omega:g}, engine {opts.engine}")


def _run_flags_given(args: argparse.Namespace) -> list[str]:
    """The run-option flags of the command line that differ from their defaults (``--measure``, ``--vehicles``...)."""
    given, default = _run_options(args), RunOptions()
    return [_flag(f.name) for f in fields(RunOptions) if getattr(given, f.name) != getattr(default, f.name)]


def _experiment_from_args(args: argparse.Namespace) -> Experiment:
    from rsopt.core.methods import parse_variants
    from rsopt.experiment.spec import parse_floats, parse_seeds, user_instance
    from rsopt.experiment.toml import load_experiment

    given = [f"--{k.replace('_', '-')}" for k in ("instance", "network", "trips", "trips_kind", "zones", "trips_window",
                                                   "methods", "seeds") if getattr(args, k)]
    if args.config:
        if given:
            raise InputError(f"--config gives the experiment: drop {', '.join(given)} (or drop --config)")
        flags = _run_flags_given(args)
        if flags:  # they would be ignored: the file's [options] are the sweep's
            raise InputError(f"--config gives the run options too: drop {', '.join(flags)} and set them in the "
                             "file's [options] (or drop --config)")
        try:
            exp = load_experiment(args.config)
        except InputError as exc:  # the library names the file; the command line says which option gave it
            raise InputError(f"--config {exc}") from None
        exp = replace(exp, options=_compare_measure(exp.options))
        if args.run_timeout is not None:
            exp = replace(exp, run_timeout=args.run_timeout)
        if args.baseline is not None:
            exp = replace(exp, baseline=args.baseline or None)
            if args.baseline:
                check_baseline(args.baseline, [v.label for v in exp.variants])
        return exp
    if args.network and args.instance:
        raise InputError("give either --instance or --network, not both")
    if args.trips and not args.network:
        raise InputError("--trips needs --network (the map the trips are matched to)")
    missing = [f for f in ("--instance", "--methods", "--seeds") if f not in given
               and not (f == "--instance" and args.network)]
    if missing:
        raise InputError(f"give {', '.join(missing)} (or an experiment file with --config)")
    timeout = args.run_timeout if args.run_timeout is not None else 1800.0
    if not timeout > 0:
        raise InputError(f"--run-timeout {timeout:g} is not a positive number of seconds")
    opts = _compare_measure(_run_options(args))
    names: list[str | InstanceRef] = []
    if not args.network:
        names = [x.strip() for x in args.instance.split(",")]
        for n in args.instance.split(","):
            get_instance(n.strip())  # an unknown name is one line now, not a failed row per run
    variants = parse_variants(args.methods)
    if args.baseline:  # asked for by name: it must be one of the variants (the default gh need not be)
        check_baseline(args.baseline, [v.label for v in variants])
    seeds = tuple(parse_seeds(args.seeds))
    omegas = tuple(parse_floats(args.omega, name="omega", lo=0.0, hi=1.0))
    if args.network:  # read, matched and checked last (it takes a while), as `rsopt run --network` does
        reading = _trips_reading(args)
        names = [user_instance(args.network, args.trips, options=opts, zones=args.zones,
                               reading=tuple(reading.items()))[0]]
    return Experiment(
        instances=tuple(names), variants=tuple(variants), seeds=seeds, omegas=omegas, options=opts,
        baseline=(args.baseline if args.baseline is not None else "gh") or None, run_timeout=timeout,
    )


def _user_instance_lines(exp: Experiment, args: argparse.Namespace) -> list[str]:
    """What reading each user's network and trips kept and dropped (:func:`_demand_lines`), once checks pass.

    The sweep's own checks are made first, so that an error is still the only line on stderr.
    """
    from rsopt.experiment.spec import resolve_instance
    from rsopt.experiment.store import SweepStore
    from rsopt.experiment.sweep import check_experiment, check_workers

    refs = [i for i in exp.instances if isinstance(i, InstanceRef) and i.user]
    if not refs:
        return []
    check_experiment(exp, exp.specs())
    check_workers(args.workers)
    SweepStore(Path(args.out)).check(resume=args.resume, force=args.force)
    lines = []
    for ref in refs:
        opts = ref.options(exp.options)
        found = _demand_lines(resolve_instance(ref, opts), opts)
        lines += [f"{ref.name}: {x}" if not ref.name.startswith("custom:") else x for x in found]
    return lines


def _compare_measure(opts: RunOptions) -> RunOptions:
    """``rsopt compare`` measures the cohort unless a measure is given (``rsopt run`` keeps the instance's rule)."""
    return replace(opts, measure="cohort") if opts.measure is None else opts


def _command_line(args: argparse.Namespace) -> str:
    """The command as the user typed it, for the report."""
    return "rsopt " + " ".join(shlex.quote(a) for a in (args.argv or []))


def _sweep(exp: Experiment, args: argparse.Namespace, *, scheduler: str | None = None,
           preface: Preface | None = None) -> tuple[pd.DataFrame, int]:
    """Run the sweep of ``rsopt compare`` or ``reproduce``: its run table and the exit code (0, 130, 143)."""
    from rsopt.experiment.sweep import run_experiment, write_results

    command = _command_line(args)
    term = _Sigterm(_Terminated)  # the sweep stops as on Ctrl-C, keeping its finished runs
    with term.raising():
        # alarm: the stuck-run SIGALRM in this process is ours to arm (rsopt.experiment.executors.run_alarm)
        done = run_experiment(exp, Path(args.out), workers=args.workers, scheduler=scheduler, resume=args.resume,
                              force=args.force, progress=not args.quiet, alarm=True)
    with term.deferred():  # a SIGTERM now waits until the tables and the report are written
        runs = write_results(done, command=command, preface=preface)
    return runs, 143 if term.received else 130 if done.stopped or term.interrupted else 0


def cmd_compare(args: argparse.Namespace) -> int:
    from rsopt.experiment.sweep import comparison_metric, console_table

    exp = _experiment_from_args(args)
    if not args.out.strip():
        raise InputError("--out is empty: give a folder for the comparison")
    for line in _user_instance_lines(exp, args):
        print(f"rsopt: {line}", file=sys.stderr)
    runs, code = _sweep(exp, args, scheduler=args.scheduler)
    if len(runs):
        print(console_table(runs, exp.baseline, comparison_metric(exp.specs())))
    print(f"wrote {Path(args.out) / 'report.md'}, runs.csv, passengers.csv, figures/")
    if code:
        print(f"rsopt: stopped; {int(runs['status'].notna().sum())} finished runs kept: add --resume to finish",
              file=sys.stderr)
    return code


def cmd_reproduce(args: argparse.Namespace) -> int:
    from rsopt.experiment.reproduce import PaperPreface, plan
    from rsopt.experiment.spec import parse_seeds
    from rsopt.experiment.sweep import console_table

    seeds = tuple(parse_seeds(args.seeds)) if args.seeds else None
    exp = plan(args.quick, seeds, engine=args.engine, travel_times=args.travel_times, cohort=not args.no_cohort)
    if not args.out.strip():
        raise InputError("--out is empty: give a folder for the reproduction")
    load_engine(args.engine).check(exp.options)
    preface = PaperPreface(args.quick, engine=args.engine, travel_times=args.travel_times)
    runs, code = _sweep(exp, args, preface=preface)
    if len(runs):
        print(console_table(runs, exp.baseline))
    print(f"wrote {Path(args.out) / 'report.md'} (the paper's tables beside ours, each claim checked), runs.csv")
    return code


def cmd_quote(args: argparse.Namespace) -> int:
    from rsopt.experiment.quote import check, quotes, write

    files = [Path(f) for f in args.files]
    for f in files:
        if not f.is_file():
            raise InputError(f"{str(f)!r} is not a file")
    n = sum(len(quotes(f)) for f in files)
    if args.write:
        changed = write(files)
        print(f"{n} quotes in {len(files)} files; rewrote {len(changed)}: {', '.join(map(str, changed)) or 'none'}")
        return 0
    stale = check(files)
    for line in stale:
        print(line)
    print(f"{n} quotes in {len(files)} files, {len(stale)} differ from their records")
    return 1 if stale else 0


def cmd_report(args: argparse.Namespace) -> int:
    from rsopt.experiment.sweep import console_table, report_folder

    folder = Path(args.dir)
    term = _Sigterm(_Terminated)
    with term.deferred():  # SIGTERM and Ctrl-C wait until the report (and each packed file) is written
        try:
            done = report_folder(folder, pack=args.pack)
        except InputError as exc:  # the folder is DIR here, not --out
            if exc.param != "out":
                raise
            raise InputError(str(exc).removeprefix("out ")) from None
    print(console_table(done.runs, done.baseline, done.metric))
    if len(done.runs) < done.listed:
        print(f"rsopt: partial: {len(done.runs)} of {done.listed} runs of sweep.json have records (the sweep was "
              "stopped): --resume finishes it", file=sys.stderr)
    print(f"wrote {folder / 'report.md'} and its figures again from {folder / 'runs'}")
    if args.pack:
        print(f"gzipped the passengers of {done.packed} files (runs/*.passengers.csv, passengers.csv)")
    if term.received or term.interrupted:
        print("rsopt: stopped (the report was written whole)", file=sys.stderr)
        return 143 if term.received else 130
    return 0


def _add_trips_flags(p: argparse.ArgumentParser) -> None:
    """``--trips`` and how it is read: the flags of run, compare and calibrate."""
    p.add_argument("--trips", help="your own TLC trip file, Parquet or CSV, of any kind (yellow, green, fhv, fhvhv), "
                   "matched to --network (docs/instances.md)")
    p.add_argument("--trips-kind", choices=("yellow", "green", "fhv", "fhvhv"),
                   help="the TLC kind of --trips (default: told by its columns; a file of another kind is refused)")
    p.add_argument("--zones", metavar="FILE",
                   help="the TLC taxi-zone shapefile or GeoJSON (LocationID and a polygon per zone, any coordinate "
                   "system), for trips with zone numbers instead of coordinates (yellow and green since July 2016, "
                   "fhv, fhvhv)")
    p.add_argument("--zone-rule", choices=("random-edge", "centroid"), default=READING_DEFAULTS["zone_rule"],
                   help="a zone to a network point: random-edge (the midpoint of a seeded random drivable edge inside "
                   "the zone, the default) or centroid (the network point nearest the zone's centroid)")
    p.add_argument("--zone-seed", type=int, default=READING_DEFAULTS["zone_seed"],
                   help="the seed of --zone-rule random-edge (default 0)")
    p.add_argument("--trips-window", metavar="FIRST,LAST",
                   help="keep the trips requested between two timestamps (YYYY-MM-DD HH:MM:SS), filtered while "
                   "--trips is read: a month's file need not fit in memory")


def _trips_reading(args: argparse.Namespace) -> dict[str, Any]:
    """How ``--trips`` is read (``rsopt.instances.tlc.match_trips``' settings), refused without ``--trips``."""
    given = [f for f, v in (("--trips-kind", args.trips_kind), ("--zones", args.zones),
                            ("--trips-window", args.trips_window)) if v is not None]
    if given and not args.trips:
        raise InputError(f"{given[0]} needs --trips (the trip file it reads)")
    return {"trips_kind": args.trips_kind, "zone_rule": args.zone_rule, "zone_seed": args.zone_seed,
            "trips_window": args.trips_window}


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """The options a run and a comparison share: fleet, demand, stop rule, engine."""
    p.add_argument("--vehicles", type=int, help="fleet size (default: the instance's)")
    p.add_argument("--capacity", type=int, help="seats per vehicle (default: the instance's)")
    p.add_argument("--rate", type=float, help="requests per minute (TLC demand: resample at this rate)")
    p.add_argument("--end-time", type=float,
                   help="stop after this many simulated seconds (default: the instance's stop rule; shipped "
                   "instances stop on deliveries, a --trips replay an hour after its last request)")
    p.add_argument("--deliveries", type=int,
                   help="stop after this many measured deliveries (default: the instance's: 30 on aa-downtown "
                   "and grid-11, 50 on nyc-10x10, 160 on nyc-midtown)")
    p.add_argument("--warmup", type=float,
                   help="simulated seconds before measurement starts (default: the instance's, 1200 for the "
                   "shipped instances, 0 for a --trips replay); an --end-time within the warm-up is refused")
    p.add_argument("--measure", choices=MEASURES,
                   help="which passengers the metrics average: 'cohort', those requesting in a window after the "
                   "warm-up, the same for every method (the default of compare), or 'first-k', each method's "
                   "first --deliveries deliveries (the paper's rule, the default of run); docs/compare.md")
    p.add_argument("--window", type=float, metavar="SECONDS",
                   help="the cohort's window after the warm-up (default: about the instance's K requests, "
                   "60 K / rate; --deliveries or --end-time size it instead when given)")
    p.add_argument("--drain", type=float, metavar="SECONDS",
                   help="how long after the window a cohort run waits for its passengers at most (default 7200)")
    p.add_argument("--max-wait", type=float, metavar="SECONDS",
                   help="service guarantee: every request is picked up within this many seconds of its request "
                   "or rejected (by the method, or by the engine at the deadline); default none, the paper's "
                   "model, in which every request is served however long it waits; inf: no limit; "
                   "docs/formulation.md")
    p.add_argument("--max-delay", type=float, metavar="SECONDS",
                   help="service guarantee: the methods plan every drop-off by the request time plus the direct "
                   "ride time plus this many seconds (a later one is counted as a late drop-off); default none")
    p.add_argument("--speed-factor-sigma", type=float, default=0.0,
                   help="per-edge speed factor N(1, sigma) clipped to [0.8, 1.2] (default 0: free flow)")
    p.add_argument("--travel-times", default="free", metavar="MODEL",
                   help="the travel times every method plans on: free (default: length over the nominal speed), "
                   "file:PATH (per-edge times, per time bin, CSV or SUMO edgeData, as rsopt calibrate writes) "
                   "or online[:refresh_s=S+prior_weight=N+window_s=S+turn_waits=0|1+prior=PATH] (learned from "
                   "the run's traversals); docs/traveltimes.md")
    p.add_argument("--engine", default="builtin", help="what moves the vehicles: builtin (default) or sumo")
    # Engine settings (docs/sumo.md): passed to the engine as RunOptions.engine_options.
    p.add_argument("--engine-option", action="append", default=[], metavar="NAME=VALUE",
                   help="an engine setting, repeatable (builtin: move_times=PATH; sumo: step_s, pickup_dwell_s, "
                        "dropoff_dwell_s, turns, max_steps, keep_dir)")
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


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``rsopt: error: run: ...``) and no abbreviated options."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)  # `--vehicle 3` is a mistake, not `--vehicles 3`
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> Any:
        command = self.prog.partition(" ")[2]
        where = f"{command}: " if command else ""
        see = f"rsopt {command} --help" if command else "rsopt --help"
        self.exit(2, f"rsopt: error: {where}{message} (see `{see}`)\n")


DESCRIPTION = ("Ride-sharing dispatch methods on real road networks: run one method (rsopt run), compare several "
               "(rsopt compare), list the instances (rsopt instances).")

SUMMARY_WORDS = ("The last lines of a run: 'measured' counts the passengers delivered after the warm-up that the "
                 "metrics W, Y and WS average over; 'delivered' all passengers delivered; 'waiting' the requests "
                 "not yet picked up when the run ended.")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rsopt", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("instances", help="list the shipped instances")
    p.add_argument("--json", action="store_true", help="print a JSON list of objects")
    p.set_defaults(func=cmd_instances)

    p = sub.add_parser("run", help="simulate one method on one instance and write the run files",
                       description="Simulate one method on one instance and write passengers.csv, decisions.csv "
                       "and summary.json. The settings that shape the run (fleet, rate, warm-up, stop rule, "
                       "seed, omega) are echoed in one line on stderr first.", epilog=SUMMARY_WORDS)
    p.add_argument("--instance", help="a shipped instance (see `rsopt instances`)")
    p.add_argument("--network", help="your own SUMO (.net.xml[.gz]) or OpenStreetMap (.osm[.xml][.gz]) file")
    _add_trips_flags(p)
    p.add_argument("--method", required=True,
                   help=f"one of: {', '.join(method_names())}; parameters as METHOD:name=value[+name=value]")
    p.add_argument("--seed", type=int, default=1, help="seed of the demand, the fleet and any noise (default 1)")
    p.add_argument("--omega", type=float, default=0.5,
                   help="weight of waiting against travel time, in [0, 1] (default 0.5)")
    p.add_argument("--out", required=True, help="folder for passengers.csv, decisions.csv, summary.json")
    p.add_argument("--force", action="store_true", help="replace the run in an --out that holds one already")
    _add_run_options(p)
    p.add_argument("--events", action="store_true", help="also write the full event log events.csv")
    p.add_argument("--trace", action="store_true",
                   help="also write events.csv and trace.json, what `rsopt replay` draws (docs/replay.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or progress lines on stderr")
    p.add_argument("--sumo-gui", action="store_true", help="watch the run in sumo-gui (with --engine sumo)")
    p.add_argument("--sumo-fcd", metavar="FILE", help="write SUMO's FCD trajectories to FILE for replay")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("compare", help="run several methods on the same instances and seeds, and compare them",
                       description="Run every combination of instance, method variant, seed and omega; write "
                       "runs.csv, passengers.csv, report.md and figures/ (docs/compare.md).")
    p.add_argument("--instance", help="shipped instance names, comma-separated")
    p.add_argument("--network", help="your own SUMO (.net.xml[.gz]) or OpenStreetMap (.osm[.xml][.gz]) file, "
                   "instead of --instance")
    _add_trips_flags(p)
    p.add_argument("--methods", help="method variants, comma-separated: METHOD[:name=value[+name=value]]")
    p.add_argument("--seeds", help="seeds: a list 1,2,3 or a range 1-10 (or both: 1-5,9)")
    p.add_argument("--omega", default="0.5", help="omega values, comma-separated (default 0.5)")
    p.add_argument("--config", help="a TOML experiment file instead of --instance/--network/--methods/--seeds")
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
                       description="Run the paper's settings (§V) on the shipped instances and write a "
                       "report with the paper's numbers and ours side by side, every claim checked.")
    p.add_argument("--quick", action="store_true", help="a reduced grid (1 seed, shorter NYC runs): ~10 min")
    p.add_argument("--engine", default="builtin",
                   help="what moves the vehicles: builtin (default) or sumo (as the paper's own experiments)")
    p.add_argument("--travel-times", default="free", metavar="MODEL",
                   help="the travel times the methods plan on (free, file:PATH, online[:...]; docs/traveltimes.md)")
    p.add_argument("--seeds", help="seeds (default 1-3, or 1 with --quick)")
    p.add_argument("--no-cohort", action="store_true",
                   help="only the paper's first-K runs: not every one of them again on a cohort beside it (the "
                   "quick grid has none)")
    p.add_argument("--out", default="runs/reproduce", help="folder of the reproduction (default runs/reproduce)")
    p.add_argument("--workers", type=int, help="parallel runs (default: the number of cores)")
    p.add_argument("--resume", action="store_true", help="finish a reproduction in --out")
    p.add_argument("--force", action="store_true", help="start again in an --out that holds one")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("report", help="write the report of a comparison again from its run records",
                       description="Write report.md and figures/ of a comparison folder (rsopt compare or "
                       "reproduce) again from its records alone (sweep.json, runs/*.json and their passengers), "
                       "without running anything: byte for byte the report the sweep wrote, with the statistics "
                       "of this version of rsopt.")
    p.add_argument("dir", metavar="DIR", help="the folder of the comparison (its --out)")
    p.add_argument("--pack", action="store_true",
                   help="then gzip the passengers files, for a folder kept in a repository (still readable)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("calibrate", help="measure per-edge travel times in a run, for --travel-times file:PATH",
                       description="Run a simple dispatcher on an instance (in SUMO by default) and write the "
                       "per-edge, per-bin times its vehicles drove as a CSV (edge, from_s, to_s, time_s, n) that "
                       "--travel-times file:PATH and --engine-option move_times=PATH read (docs/traveltimes.md).")
    p.add_argument("--instance", help="a shipped instance (see `rsopt instances`)")
    p.add_argument("--network", help="your own SUMO (.net.xml[.gz]) or OpenStreetMap (.osm[.xml][.gz]) file")
    _add_trips_flags(p)
    p.add_argument("--method", default="gh", help="the dispatcher whose vehicles measure the network (default gh)")
    p.add_argument("--seeds", default="901", help="seeds of the runs whose traversals are pooled: a list 901,902 "
                   "or a range 901-903 (default 901: use seeds no comparison measures on)")
    p.add_argument("--omega", type=float, default=0.5, help="the method's omega (default 0.5)")
    p.add_argument("--bin", type=float, default=900.0, metavar="SECONDS",
                   help="width of the time bins (default 900)")
    p.add_argument("--out", required=True, help="the CSV to write")
    _add_run_options(p)
    p.set_defaults(func=cmd_calibrate, engine="sumo")

    p = sub.add_parser("quote", help="check (or rewrite) the numbers Markdown files quote from sweep records",
                       description="Every '<!-- rsopt quote KIND FOLDER ... -->TEXT<!-- rsopt end -->' of the files "
                       "is regenerated from the records of the sweep folders it names (relative to the file): "
                       "without --write, each quote whose TEXT differs is one line and the exit status is 1; "
                       "with --write, the TEXTs are rewritten. Kinds: rsopt/experiment/quote.py.")
    p.add_argument("files", metavar="FILE", nargs="+", help="Markdown files")
    p.add_argument("--write", action="store_true", help="rewrite the quotes from their records")
    p.set_defaults(func=cmd_quote)

    register_check_method(sub)
    register_replay(sub)
    for ep in sorted(entry_points(group="rsopt.commands"), key=lambda e: e.name):
        ep.load()(sub)
    return parser


def _flag(param: str) -> str:
    """The flag of a library parameter: ``rate_per_min`` -> ``--rate``, ``workers`` -> ``--workers``."""
    return OPTION_FLAGS.get(param) or _CLI_FLAGS.get(param) or "--" + param.replace("_", "-")


#: Parameters whose flag is not their name and that a sweep's settings do not name (``OPTION_FLAGS`` does).
_CLI_FLAGS = {"engine_options": "--engine-option"}


#: A quoted value in a message (a path, a name): the user's own text, never renamed.
_QUOTED = re.compile(r"'(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\"")


def _for_command_line(exc: InputError) -> str:
    """The library's message with the parameters it names called by their flags (``vehicles 0`` -> ``--vehicles 0``)."""
    text = str(exc)
    if exc.param is not None and re.match(rf"{re.escape(exc.param)}(?![\w-])", text):
        text = _flag(exc.param) + text[len(exc.param):]
    if not exc.mentions:
        return text
    word = re.compile(r"(?<![\w-])(" + "|".join(map(re.escape, exc.mentions)) + r")(?![\w-])")
    out, at = [], 0
    for q in _QUOTED.finditer(text):
        out += [word.sub(lambda m: _flag(m.group(1)), text[at:q.start()]), q.group()]
        at = q.end()
    out.append(word.sub(lambda m: _flag(m.group(1)), text[at:]))
    return "".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C while the parser is built or the arguments read: no traceback
        print("rsopt: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:  # name the subcommand whose arguments they are, not the top-level usage
            print(f"rsopt: error: {args.command}: unrecognized arguments: {' '.join(extra)} "
                  f"(see `rsopt {args.command} --help`)", file=sys.stderr)
            return 2
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed in one line
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    args.argv = argv
    try:
        return int(args.func(args))
    except InputError as exc:
        print(f"rsopt: error: {_for_command_line(exc)}", file=sys.stderr)
        return 2
    except PolicyError as exc:
        print(f"rsopt: policy error: {exc}", file=sys.stderr)
        return 1
    except _Terminated:  # SIGTERM outside a sweep's runs (before they began, or as they ended)
        print(f"rsopt: stopped ({_SIGTERM_REASON})", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("rsopt: interrupted", file=sys.stderr)
        return 130
    except RunStopped as exc:  # SIGTERM before the simulation began or after it: nothing half-written
        print(f"rsopt: stopped ({exc.reason})", file=sys.stderr)
        return 143
    except BrokenPipeError:  # the reader of our output went away (`rsopt ... | head`): not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
