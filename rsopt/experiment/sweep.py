"""Sweeps: several methods on the same instances, seeds and clock, each finished run kept on disk.

A sweep is a list of :class:`~rsopt.experiment.spec.RunSpec`. Each run is executed where the caller
asks (:mod:`rsopt.experiment.executors`) and its record saved at once by this process
(:class:`~rsopt.experiment.store.SweepStore`), so an interrupted sweep (SIGINT, SIGTERM, SIGKILL, a
power cut) loses no finished run, and ``resume`` skips every run whose record is there and intact and
redoes the others. The tables (``runs.csv``, ``passengers.csv``) and the report are rebuilt from the
records.

The library installs no signal handler and decides no exit code: an interrupt (``KeyboardInterrupt``,
or whatever the caller raises as one) stops :func:`run_experiment`, which keeps the finished runs and
says it was stopped; :func:`write_results` then writes a partial report. ``rsopt compare`` maps
SIGTERM onto that and the outcome onto its exit code.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from rsopt.core.errors import InputError
from rsopt.core.records import EndKind
from rsopt.engines.base import load_engine, stop_rule
from rsopt.experiment.executors import connect_dask, execute, run_dask, run_pool
from rsopt.experiment.files import atomic_write
from rsopt.experiment.progress import SweepProgress
from rsopt.experiment.report import method_table, paired_ratios, ratio_summary, report_markdown, write_figures
from rsopt.experiment.runner import package_versions
from rsopt.experiment.spec import Experiment, RunSpec
from rsopt.experiment.store import RUN_COLUMNS, SweepStore, finished_records


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def run_sweep(
    specs: Sequence[RunSpec], store: SweepStore, *, workers: int = 1, client: Any = None,
    run_timeout: float | None = None, progress: SweepProgress | None = None,
    records: dict[str, dict[str, Any]] | None = None, alarm: bool = False,
) -> list[dict[str, Any]]:
    """Execute every spec without a finished record, saving each as it finishes; return all records.

    ``records`` (from :func:`finished_records`) is updated in place as runs finish, so a caller that
    is interrupted still holds every finished run without reading the store again. ``alarm`` arms the
    stuck-run alarm for runs executed in this process (``workers=1``; see
    :func:`~rsopt.experiment.executors.run_alarm`).
    """
    records = finished_records(specs, store) if records is None else records
    todo = [s for s in specs if s.key not in records]
    progress = progress or SweepProgress(len(specs), len(records), enabled=False)

    def done(rec: dict[str, Any]) -> None:
        records[rec["spec"]["key"]] = dict(rec)
        store.save(rec)
        progress.finished(rec["row"])

    if todo:
        if client is not None:
            run_dask(todo, client, run_timeout, done)
        elif workers <= 1:
            for s in todo:
                def report(t: float, m: int, s: RunSpec = s) -> None:
                    progress.running(_describe_progress(s, t, m))

                rec = execute(s, run_timeout, report, alarm=alarm)
                if rec.get("end_kind") == EndKind.INTERRUPTED.name:  # an interrupt reached the simulator: not
                    raise KeyboardInterrupt  # a finished run, so it is not saved and a resume redoes it
                done(rec)
        else:
            run_pool(todo, workers, run_timeout, done, progress)
    return [records[s.key] for s in specs if s.key in records]


def _describe_progress(spec: RunSpec, t: float, measured: int) -> str:
    stop = spec.options
    goal = f"{measured}/{stop.deliveries} measured" if stop.deliveries else f"t={t:.0f} s"
    return f"{spec.variant.label} {spec.instance} s{spec.seed}: t={t:.0f} s, {goal}"


@dataclass(frozen=True)
class SweepRun:
    """A sweep as far as it went: its runs, the finished records by key, and whether it was stopped early."""

    experiment: Experiment
    store: SweepStore
    specs: tuple[RunSpec, ...]
    records: dict[str, dict[str, Any]]
    stopped: bool

    @property
    def finished(self) -> list[dict[str, Any]]:
        """The finished records in the sweep's order."""
        return [self.records[s.key] for s in self.specs if s.key in self.records]


def run_experiment(
    experiment: Experiment, out: Path, *, workers: int | None = None, scheduler: str | None = None,
    resume: bool = False, force: bool = False, progress: bool = True, alarm: bool = False,
) -> SweepRun:
    """Run ``experiment`` into ``out``, keeping each finished run; see :func:`sweep` for the arguments.

    Every input is checked before anything is created (errors name the parameter: ``workers``,
    ``engine``, ``out``). An interrupt (``KeyboardInterrupt`` or a subclass) ends the sweep early:
    the runs under way are dropped, the finished ones kept, and the result says ``stopped``.
    """
    specs = experiment.specs()
    check_experiment(experiment, specs)
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise InputError(f"workers {workers} is not >= 1", param="workers")
    store = SweepStore(out)
    store.check(resume=resume, force=force)
    # The cluster is reached before the folder is touched: an unreachable one leaves the disk as it was.
    client = connect_dask(scheduler) if scheduler else None
    stopped = False
    try:
        store.prepare(specs, experiment.settings(), resume=resume, force=force)
        records = finished_records(specs, store)
        bar = SweepProgress(len(specs), len(records), enabled=progress)
        try:
            run_sweep(specs, store, workers=workers, client=client, run_timeout=experiment.run_timeout,
                      progress=bar, records=records, alarm=alarm)
        except KeyboardInterrupt:  # the finished runs are saved already; a resume finishes the sweep
            stopped = True
        finally:
            bar.close()
    except BaseException:
        store.release()
        raise
    finally:
        if client is not None:
            client.close()
    return SweepRun(experiment, store, tuple(specs), records, stopped)


def check_baseline(baseline: str, variants: Sequence[str]) -> None:
    """Refuse a reference variant that was asked for and is not in the sweep (its ratios would be missing)."""
    if baseline not in variants:
        raise InputError(f"baseline {baseline!r} is not a variant of the sweep (one of: {', '.join(variants)}; "
                         "'' for none)", param="baseline")


def check_experiment(experiment: Experiment, specs: Sequence[RunSpec]) -> None:
    """Refuse, before anything is written, what every run of the sweep would refuse one by one.

    The engines and their options, each instance's stop rule under the sweep's options, the seeds and
    the wall-time limit: a mistake in any of them is one line now rather than a sweep of error rows.
    (A reference variant that was asked for is checked by :func:`check_baseline` where it is given.)
    """
    if not specs:
        raise InputError("the sweep has no runs (no instance, variant, seed or omega)")
    for opts in dict.fromkeys(s.options for s in specs):
        load_engine(opts.engine).check(opts)
    for s in {(s.ref, s.options): s for s in specs}.values():
        stop_rule(s.load_instance(), s.options)
    negative = sorted({s.seed for s in specs if s.seed < 0})
    if negative:
        raise InputError(f"seeds: seed {negative[0]} is not an integer >= 0", param="seeds")
    timeout = experiment.run_timeout
    if timeout is not None and not timeout > 0:
        raise InputError(f"run_timeout {timeout:g} is not a positive number of seconds", param="run_timeout")



def write_results(
    done: SweepRun, *, command: str = "rsopt compare", figures: bool = True,
    preface: Callable[[pd.DataFrame], str] | None = None,
) -> pd.DataFrame:
    """Write the tables, report and figures of ``done`` (a partial report when it was stopped); return runs."""
    exp, out = done.experiment, done.store.out
    finished = done.finished
    try:
        runs, passengers = write_tables(done.store, finished)
        if len(runs):
            if figures:
                write_figures(out, runs, passengers, exp.baseline)
            text = report_markdown(runs, exp.baseline, title=exp.title or "Comparison",
                                   command=command, versions=package_versions(), figures=figures,
                                   preface=preface(runs) if preface is not None else "")
            if done.stopped:
                text += (f"\n**Partial:** the sweep was stopped after {len(finished)} of {len(done.specs)} runs; "
                         "run the same command with `--resume` to finish it.\n")
            atomic_write(out / "report.md", text)
    finally:
        done.store.release()  # the folder is free for the next command
    return runs


def sweep(
    experiment: Experiment, out: Path, *, workers: int | None = None, scheduler: str | None = None,
    resume: bool = False, force: bool = False, command: str = "rsopt compare", progress: bool = True,
    figures: bool = True, preface: Callable[[pd.DataFrame], str] | None = None, alarm: bool = False,
) -> tuple[pd.DataFrame, bool]:
    """Run ``experiment`` into ``out`` and write its tables, report and figures.

    Returns the run table and whether the sweep was stopped early by an interrupt (the finished runs
    are kept and tabulated; ``resume=True`` completes the sweep later). ``workers`` local processes
    (default: the cores), or the Dask cluster at ``scheduler``; ``force`` starts a sweep in ``out``
    again; ``alarm``: see :func:`run_sweep`.
    """
    done = run_experiment(experiment, out, workers=workers, scheduler=scheduler, resume=resume, force=force,
                          progress=progress, alarm=alarm)
    runs = write_results(done, command=command, figures=figures, preface=preface)
    return runs, done.stopped


def tables(records: Sequence[dict[str, Any]]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``runs.csv`` and ``passengers.csv`` of the records, in the sweep's order."""
    rows = pd.DataFrame([r["row"] for r in records], columns=RUN_COLUMNS)
    frames = [pd.read_csv(io.StringIO(r["passengers_csv"])) for r in records if r.get("passengers_csv")]
    passengers = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    return rows, passengers


def write_tables(store: SweepStore, records: Sequence[dict[str, Any]]) -> tuple[pd.DataFrame, pd.DataFrame]:
    runs, passengers = tables(records)
    atomic_write(store.out / "runs.csv", runs.to_csv(index=False, float_format="%.6g", lineterminator="\n"))
    atomic_write(store.out / "passengers.csv",
                  passengers.to_csv(index=False, float_format="%.6f", lineterminator="\n"))
    return runs, passengers


def console_table(runs: pd.DataFrame, baseline: str | None) -> str:
    """A compact plain-text summary of every setting (what ``rsopt compare`` prints)."""
    mt = method_table(runs)
    rs = ratio_summary(paired_ratios(runs, baseline)) if baseline else pd.DataFrame()
    lines = []
    for setting in dict.fromkeys(runs["setting"]):
        seeds = sorted(runs[runs["setting"] == setting]["seed"].unique())
        lines.append(f"{setting}  (seeds {','.join(str(s) for s in seeds)})")
        ref = f"WS / {baseline or '-'} [95% CI]"
        lines.append(f"  {'method':<34} {'ok':>5} {'W min':>6} {'Y min':>6} {'WS':>7}  {ref:<26} {'p95 ms':>7}")
        for r in mt[mt["setting"] == setting].itertuples():
            ratio = ""
            if baseline and len(rs):
                q = rs[(rs["setting"] == setting) & (rs["variant"] == r.variant)]
                if len(q):
                    q0 = q.iloc[0]
                    ci = (f" [{q0.ci_low:.3f}, {q0.ci_high:.3f}]" if math.isfinite(q0.ci_low) else "")
                    ratio = f"{q0.ratio_mean:.3f}{ci}"
                elif r.variant == baseline:
                    ratio = "1 (reference)"

            def f(x: float, nd: int) -> str:
                return f"{x:.{nd}f}" if math.isfinite(x) else "-"

            lines.append(f"  {r.variant:<34} {r.ok:>2}/{r.runs:<2} {f(r.W_min, 2):>6} {f(r.Y_min, 2):>6} "
                         f"{f(r.WS, 4):>7}  {ratio:<26} {f(r.ms_p95, 2):>7}")
    return "\n".join(lines)
