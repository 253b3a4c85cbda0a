"""Sweeps: several methods on the same instances, seeds and clock, each finished run kept on disk.

A sweep is a list of :class:`RunSpec` (instance, engine, method variant, seed, ω, run options). Each
run is executed by :func:`execute` (in this process, a local process pool, or a Dask cluster: the
results do not depend on where, wall-time columns aside) and written at once and atomically under
``DIR/runs/`` by the process that started the sweep: first its passengers, then its record, whose
presence marks the run finished. ``--resume`` skips every run whose record is there and intact and
redoes the others, so an interrupted sweep (SIGINT, SIGTERM, SIGKILL, a power cut) loses no finished
run. The tables (``runs.csv``, ``passengers.csv``) and the report are rebuilt from the records.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields
from multiprocessing.context import BaseContext
from pathlib import Path
from typing import Any

import pandas as pd

from rsopt.core.errors import InputError, RunStopped
from rsopt.core.instances import get_instance
from rsopt.core.methods import Variant, variant
from rsopt.core.model import Objective
from rsopt.core.records import EndKind, EndReason, StopRule
from rsopt.engines.base import RunOptions, load_engine
from rsopt.engines.contract import short_note
from rsopt.experiment.files import atomic_write, json_default, prepare_out
from rsopt.experiment.progress import SweepProgress as Progress
from rsopt.experiment.runner import package_versions

#: The per-run table, in this column order (``docs/compare.md`` defines each column).
RUN_COLUMNS = [
    "instance", "engine", "method", "variant", "seed", "omega", "vehicles", "capacity", "rate_per_min",
    "requests", "served", "measured", "mean_wait_min", "mean_travel_min", "p95_wait_min", "p95_travel_min",
    "mean_detour", "occupancy", "weighted_sum", "waiting_at_end", "onboard_at_end", "empty_km", "total_km",
    "decisions", "fallbacks", "decision_ms_median", "decision_ms_p95", "decision_ms_max", "wall_s", "status",
    "end_reason", "setting", "key",
]
#: Columns that hold wall-clock measurements; everything else is a function of the inputs and the seed.
WALL_COLUMNS = ["decision_ms_median", "decision_ms_p95", "decision_ms_max", "wall_s"]
#: RunOptions fields a sweep may set (with their command-line flag names).
OPTION_FLAGS = {
    "vehicles": "--vehicles", "capacity": "--capacity", "rate_per_min": "--rate", "end_time_s": "--end-time",
    "deliveries": "--deliveries", "warmup_s": "--warmup", "speed_factor_sigma": "--speed-factor-sigma",
}
FORMAT = 1  # of the run records; a record of another format is redone


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything that decides its passenger outcomes."""

    instance: str
    variant: Variant
    seed: int
    omega: float
    options: RunOptions = field(default_factory=RunOptions)

    @property
    def engine(self) -> str:
        return self.options.engine

    def identity(self) -> dict[str, Any]:
        """What the run's outcome depends on (the variant's label does not count)."""
        # Only the options that differ from the defaults: a new option with a default keeps old keys valid.
        default = RunOptions()
        opts = {f.name: getattr(self.options, f.name) for f in fields(RunOptions)
                if getattr(self.options, f.name) != getattr(default, f.name)}
        # The method's full resolved parameters, not only the overrides: a run of `rhc` made before
        # its preset changed is not a run of today's `rhc`.
        params = sorted((k, v) for k, v in self.variant.parameters.items())
        return {
            "instance": self.instance, "method": self.variant.method,
            "overrides": [[k, v] for k, v in self.variant.overrides], "parameters": [[k, v] for k, v in params],
            "seed": self.seed, "omega": self.omega, "options": opts,
        }

    @property
    def key(self) -> str:
        text = json.dumps(self.identity(), sort_keys=True, default=str)
        slug = re.sub(r"[^A-Za-z0-9.=-]+", "_", f"{self.instance}-{self.variant.canonical}")[:60]
        return f"{slug}-s{self.seed}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"

    @property
    def setting(self) -> str:
        """The comparison this run belongs to: instance, engine, ω and the options given."""
        return setting_name(self.instance, self.omega, self.options)

    def rerun_command(self, out: str = "DIR") -> str:
        """The ``rsopt run`` command that repeats this run alone."""
        words = ["rsopt", "run", "--instance", self.instance, "--method", self.variant.canonical,
                 "--seed", str(self.seed), "--omega", f"{self.omega:g}"]
        if self.engine != "builtin":
            words += ["--engine", self.engine]
        for k, v in self.options.engine_options:
            words += ["--engine-option", f"{k}={v}"]
        for flag, x in given_options(self.options):
            words += [flag, f"{x:g}"]
        if self.options.check:
            words.append("--check")
        return " ".join(words + ["--out", out])

    def to_json(self) -> dict[str, Any]:
        return {**self.identity(), "label": self.variant.label, "key": self.key, "setting": self.setting,
                "rerun": self.rerun_command()}


def given_options(options: RunOptions) -> list[tuple[str, float]]:
    """The run options that override the instance's settings, as (flag, value)."""
    out = []
    for name, flag in OPTION_FLAGS.items():
        v = getattr(options, name)
        if v is not None and not (name == "speed_factor_sigma" and v == 0):
            out.append((flag, v))
    return out


def setting_name(instance: str, omega: float, options: RunOptions) -> str:
    """The name of a comparison: instance, engine and its options, ω, and the run options given."""
    parts = [instance]
    if options.engine != "builtin":
        parts.append(f"engine {options.engine}")
    parts += [f"{k}={v}" for k, v in options.engine_options]
    parts.append(f"omega {omega:g}")
    parts += [f"{flag.lstrip('-')} {v:g}" for flag, v in given_options(options)]
    if options.check:
        parts.append("check")
    return ", ".join(parts)


# ---------------------------------------------------------------------------------------- building sweeps
def parse_seeds(text: str | Sequence[int] | int) -> list[int]:
    """``"1,2,5"``, ``"1-10"``, ``"1-3,7"`` (or a TOML list) as a sorted list of distinct seeds."""
    if isinstance(text, bool):
        raise InputError(f"--seeds {text!r} is not a list of seeds")
    if isinstance(text, int):
        return [text]
    if isinstance(text, (list, tuple)):
        items = list(text)
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in items) or not items:
            raise InputError(f"seeds {items!r} are not a list of whole numbers")
        return sorted(set(items))
    if not isinstance(text, str):
        raise InputError(f"seeds {text!r} are not a list of whole numbers or ranges")
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(-?\d+)(?:\s*-\s*(-?\d+))?", part)
        if not m:
            raise InputError(f"--seeds {text!r}: {part!r} is not a seed or a range A-B")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if b < a:
            raise InputError(f"--seeds {text!r}: the range {part!r} is empty")
        if b - a > 100_000:
            raise InputError(f"--seeds {text!r}: the range {part!r} is too long")
        out.update(range(a, b + 1))
    return sorted(out)


def parse_floats(text: str | Sequence[float] | float, *, flag: str, lo: float, hi: float) -> list[float]:
    """A comma-separated list of numbers in ``[lo, hi]`` (``--omega 0.05,0.5,0.95``)."""
    items: list[Any]
    if isinstance(text, str):
        items = [p.strip() for p in text.split(",")]
    elif isinstance(text, (list, tuple)):
        items = list(text)
    else:
        items = [text]
    out = []
    for p in items:
        try:
            x = float(p)
        except (TypeError, ValueError):
            raise InputError(f"{flag} {text!r}: {p!r} is not a number") from None
        if not (math.isfinite(x) and lo <= x <= hi):
            raise InputError(f"{flag} {text!r}: {p!r} is not in [{lo:g}, {hi:g}]")
        out.append(x)
    if not out:
        raise InputError(f"{flag} is empty")
    return list(dict.fromkeys(out))


def build_specs(
    instances: Sequence[str], variants: Sequence[Variant], seeds: Sequence[int], omegas: Sequence[float],
    options: RunOptions,
) -> list[RunSpec]:
    """Every combination, in a fixed order (instance, ω, variant, seed)."""
    labels = [v.label for v in variants]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise InputError(f"method variants {', '.join(dup)} are given twice")
    return [RunSpec(i, v, s, w, options) for i in instances for w in omegas for v in variants for s in seeds]


# ---------------------------------------------------------------------------------------- running one
class _Deadline:
    """A run monitor: stops the run past its wall-time limit, reports progress now and then."""

    def __init__(self, limit_s: float | None, report: Callable[[float, int], None] | None = None) -> None:
        self.limit_s = limit_s
        self.stop_at = time.monotonic() + limit_s if limit_s else math.inf
        self.report = report
        self._next = 0.0

    def __call__(self, t: float, measured: int) -> None:
        now = time.monotonic()
        if now > self.stop_at:
            raise RunStopped(f"wall-time limit of {self.limit_s:g} s")
        if self.report is not None and now >= self._next:
            self._next = now + 0.5
            self.report(t, measured)


def execute(spec: RunSpec, run_timeout: float | None = None,
            report: Callable[[float, int], None] | None = None) -> dict[str, Any]:
    """Run ``spec`` and return its record: the run-table row, the summary and the passengers as CSV.

    Never raises for a run that fails: its row says why (``status``), so that one run never stops a
    sweep. The wall-time limit stops the run and keeps what it simulated (``status`` says so).
    """
    from rsopt.core.metrics import passenger_table, summarize
    from rsopt.experiment.runner import run

    t0 = time.perf_counter()
    alarm = _arm_alarm(run_timeout)
    try:
        inst = get_instance(spec.instance)
        result = run(inst, spec.variant.method, seed=spec.seed, objective=Objective(omega=spec.omega),
                     opts=spec.options, overrides=dict(spec.variant.overrides),
                     monitor=_Deadline(run_timeout, report))
        passengers = passenger_table(result)
        summary = summarize(result, passengers)
        summary["parameters"] = {"method_parameters": result.method_parameters, "engine": result.engine,
                                 "demand_source": result.requests.source,
                                 "vehicles": len(result.fleet),
                                 "capacity": sorted({int(c) for c in result.fleet.capacity})}
        error, reason = None, result.end_reason
        status = _status(summary, reason, result.stop)
    except Exception as exc:  # noqa: BLE001 - a failed run is a row, not a crashed sweep
        passengers, summary, reason, status = None, None, None, None
        error = f"error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    except RunStopped as stop:  # the alarm fired outside the simulator's own loop
        passengers, summary, reason, status = None, None, None, None
        error = str(EndReason(EndKind.STOPPED, cause=stop.reason))
    finally:
        _disarm_alarm(alarm)
    wall = time.perf_counter() - t0
    row = _row(spec, summary, status or error, wall)
    csv = ""
    if passengers is not None:
        keyed = passengers.copy()
        for col, val in reversed(list(_keys(spec).items())):
            keyed.insert(0, col, val)
        csv = keyed.to_csv(index=False, float_format="%.6f", lineterminator="\n")
    return {"format": FORMAT, "spec": spec.to_json(), "row": row, "summary": summary, "passengers_csv": csv,
            "end_kind": reason.kind.name if reason is not None else None}


def _keys(spec: RunSpec) -> dict[str, Any]:
    return {"instance": spec.instance, "engine": spec.engine, "variant": spec.variant.label, "seed": spec.seed,
            "omega": spec.omega, "setting": spec.setting}


def _arm_alarm(run_timeout: float | None) -> bool:
    """A backstop for a run stuck inside one decision: SIGALRM a minute past the limit (main thread only)."""
    if not run_timeout or threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGALRM"):
        return False

    def _fire(signum: int, frame: Any) -> None:
        raise RunStopped(f"wall-time limit of {run_timeout:g} s (stuck in one decision)")

    signal.signal(signal.SIGALRM, _fire)
    signal.setitimer(signal.ITIMER_REAL, float(run_timeout) + 60.0)
    return True


def _disarm_alarm(armed: bool) -> None:
    if armed:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, signal.SIG_DFL)


def _row(spec: RunSpec, s: dict[str, Any] | None, status: str | None, wall: float) -> dict[str, Any]:
    row: dict[str, Any] = {c: None for c in RUN_COLUMNS}
    row.update(instance=spec.instance, engine=spec.engine, method=spec.variant.method, variant=spec.variant.label,
               seed=spec.seed, omega=spec.omega, setting=spec.setting, key=spec.key, wall_s=wall)
    if s is None:
        row["status"] = status or "error"
        row["end_reason"] = status
        return row
    occ = s["occupancy"]["occupied_time_avg"]
    params = s["parameters"]
    row.update(
        vehicles=params["vehicles"], capacity=",".join(str(c) for c in params["capacity"]),
        rate_per_min=_rate(spec), requests=s["requests"], served=s["delivered"], measured=s["measured"],
        mean_wait_min=s["W_min"]["mean"], mean_travel_min=s["Y_min"]["mean"], p95_wait_min=s["W_min"]["p95"],
        p95_travel_min=s["Y_min"]["p95"], mean_detour=s["detour_mean"], occupancy=occ, weighted_sum=s["WS"],
        waiting_at_end=s["waiting_at_end"], onboard_at_end=s["onboard_at_end"],
        empty_km=s["distance_km"]["empty"], total_km=s["distance_km"]["total"], decisions=s["decisions"],
        fallbacks=s.get("fallbacks", 0),
        decision_ms_median=s["wall"]["decision_median_ms"], decision_ms_p95=s["wall"]["decision_p95_ms"],
        decision_ms_max=s["wall"]["decision_max_ms"], end_reason=s["end_reason"],
    )
    row["status"] = status
    return row


def _rate(spec: RunSpec) -> float:
    if spec.options.rate_per_min is not None:
        return float(spec.options.rate_per_min)
    return float(get_instance(spec.instance).rate_per_min)


def _status(s: dict[str, Any], reason: EndReason, stop: StopRule) -> str:
    if reason.partial:
        return f"{reason} (partial: {s['measured']} measured)"
    short = short_note(stop, s["measured"], reason)
    if short:
        return short[0]
    if s["WS"] is None:
        return "no measured passenger"
    return "ok"


# ---------------------------------------------------------------------------------------- the sweep folder
class SweepStore:
    """The folder of a sweep: ``sweep.json``, one record per finished run, the tables and the report."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.runs = out / "runs"

    def exists(self) -> bool:
        return (self.out / "sweep.json").exists() or (self.runs.exists() and any(self.runs.iterdir()))

    def prepare(self, specs: Sequence[RunSpec], settings: Mapping[str, Any], *, resume: bool, force: bool) -> None:
        if self.exists() and not (resume or force):
            raise InputError(f"--out {str(self.out)!r} holds a comparison already: add --resume to finish it, "
                             "or --force to start it again")
        prepare_out(self.out)
        self.runs.mkdir(exist_ok=True)
        if force and not resume:
            for p in self.runs.iterdir():
                p.unlink()
        doc = {"format": FORMAT, "settings": dict(settings), "versions": package_versions(),
               "runs": [s.to_json() for s in specs]}
        atomic_write(self.out / "sweep.json", json.dumps(doc, indent=1, default=str) + "\n")

    def _paths(self, key: str) -> tuple[Path, Path]:
        return self.runs / f"{key}.json", self.runs / f"{key}.passengers.csv"

    def save(self, record: dict[str, Any]) -> None:
        """Passengers first, then the record with their checksum: a record on disk means a finished run."""
        key = record["spec"]["key"]
        rec_path, pas_path = self._paths(key)
        csv = record.pop("passengers_csv")
        atomic_write(pas_path, csv)
        record["passengers_sha256"] = hashlib.sha256(csv.encode()).hexdigest()
        atomic_write(rec_path, json.dumps(record, indent=1, default=json_default) + "\n")

    def load(self, spec: RunSpec) -> dict[str, Any] | None:
        """The finished record of ``spec``, or ``None`` when it is missing, partial or corrupt."""
        rec_path, pas_path = self._paths(spec.key)
        try:
            rec = json.loads(rec_path.read_text())
            csv = pas_path.read_text()
        except (OSError, ValueError):
            return None
        if rec.get("format") != FORMAT or rec.get("spec", {}).get("key") != spec.key:
            return None
        if hashlib.sha256(csv.encode()).hexdigest() != rec.get("passengers_sha256"):
            return None
        rec["passengers_csv"] = csv
        return rec


# ---------------------------------------------------------------------------------------- executors
def _worker_init() -> None:
    """Pool workers die with the sweep (Linux) and leave SIGINT to the parent, which cancels them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _pool_execute(spec: RunSpec, run_timeout: float | None) -> dict[str, Any]:
    return execute(spec, run_timeout)


def _describe_progress(spec: RunSpec, t: float, measured: int) -> str:
    stop = spec.options
    goal = f"{measured}/{stop.deliveries} measured" if stop.deliveries else f"t={t:.0f} s"
    return f"{spec.variant.label} {spec.instance} s{spec.seed}: t={t:.0f} s, {goal}"


def finished_records(specs: Sequence[RunSpec], store: SweepStore) -> dict[str, dict[str, Any]]:
    """The intact records of ``specs`` already in ``store``, by key."""
    found = {s.key: store.load(s) for s in specs}
    return {k: r for k, r in found.items() if r is not None}


def run_sweep(
    specs: Sequence[RunSpec], store: SweepStore, *, workers: int = 1, scheduler: str | None = None,
    run_timeout: float | None = None, progress: Progress | None = None,
    records: dict[str, dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Execute every spec without a finished record, saving each as it finishes; return all records.

    ``records`` (from :func:`finished_records`) is updated in place as runs finish, so a caller that
    is interrupted still holds every finished run without reading the store again.
    """
    records = finished_records(specs, store) if records is None else records
    todo = [s for s in specs if s.key not in records]
    progress = progress or Progress(len(specs), len(records), enabled=False)

    def done(rec: dict[str, Any]) -> None:
        records[rec["spec"]["key"]] = dict(rec)
        store.save(rec)
        progress.finished(rec["row"])

    if todo:
        if scheduler:
            _run_dask(todo, scheduler, run_timeout, done, progress)
        elif workers <= 1:
            for s in todo:
                def report(t: float, m: int, s: RunSpec = s) -> None:
                    progress.running(_describe_progress(s, t, m))

                rec = execute(s, run_timeout, report)
                if rec.get("end_kind") == EndKind.INTERRUPTED.name:  # SIGINT/SIGTERM reached the simulator: not
                    raise KeyboardInterrupt  # a finished run, so it is not saved and --resume redoes it
                done(rec)
        else:
            _run_pool(todo, workers, run_timeout, done, progress)
    return [records[s.key] for s in specs if s.key in records]


def _run_pool(todo: Sequence[RunSpec], workers: int, run_timeout: float | None,
              done: Callable[[dict[str, Any]], None], progress: Progress) -> None:
    import multiprocessing as mp

    # Not "fork": a forked copy of a process that has run HiGHS inherits its thread pool without the
    # threads and spins forever. A fork server starts clean and preloads the code once.
    ctx: BaseContext
    if "forkserver" in mp.get_all_start_methods():
        server = mp.get_context("forkserver")
        server.set_forkserver_preload(["rsopt.experiment.compare", "rsopt.engines.builtin"])
        ctx = server
    else:
        ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    pending: dict[Future[dict[str, Any]], RunSpec] = {}
    queue = list(todo)
    try:
        while queue or pending:
            while queue and len(pending) < workers * 2:
                s = queue.pop(0)
                pending[pool.submit(_pool_execute, s, run_timeout)] = s
            finished, _ = wait(list(pending), timeout=1.0, return_when=FIRST_COMPLETED)
            for f in finished:
                s = pending.pop(f)
                try:
                    rec = f.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died (memory, a signal) is a row
                    rec = _failed_record(s, f"error: the worker died ({type(exc).__name__})")
                done(rec)
            if pending:
                progress.running(", ".join(f"{s.variant.label} {s.instance} s{s.seed}"
                                           for s in list(pending.values())[:workers]))
    finally:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        if pending:  # stopped early: end the runs under way at once (they are redone by --resume)
            for p in procs:
                p.terminate()


def _failed_record(spec: RunSpec, why: str) -> dict[str, Any]:
    return {"format": FORMAT, "spec": spec.to_json(), "row": _row(spec, None, why, math.nan), "summary": None,
            "passengers_csv": "", "end_kind": None}


def _run_dask(todo: Sequence[RunSpec], scheduler: str, run_timeout: float | None,
              done: Callable[[dict[str, Any]], None], progress: Progress) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install 'rsopt[cluster]'") from None
    try:
        client = Client(scheduler, timeout="20s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {scheduler!r}: cannot reach the Dask scheduler ({exc})") from None
    try:
        futures = {client.submit(execute, s, run_timeout, key=f"rsopt-{s.key}", pure=False): s for s in todo}
        for f in as_completed(list(futures)):
            s = futures[f]
            try:
                rec = f.result()
            except Exception as exc:  # noqa: BLE001
                rec = _failed_record(s, f"error: the Dask task failed ({type(exc).__name__}: {exc})")
            done(rec)
    finally:
        client.close()


# ---------------------------------------------------------------------------------------- tables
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


# ---------------------------------------------------------------------------------------- experiment files
@dataclass(frozen=True)
class Experiment:
    """What a sweep runs: instances, variants, seeds, ω values, run options, the reference method."""

    instances: tuple[str, ...]
    variants: tuple[Variant, ...]
    seeds: tuple[int, ...]
    omegas: tuple[float, ...]
    options: RunOptions
    baseline: str | None = "gh"
    run_timeout: float | None = 1800.0
    title: str = ""
    #: Runs given one by one (``rsopt reproduce``: settings that differ in their options); when given,
    #: they are the sweep and the grid fields above only describe it.
    explicit: tuple[RunSpec, ...] = ()

    def specs(self) -> list[RunSpec]:
        if self.explicit:
            return list(self.explicit)
        return build_specs(self.instances, self.variants, self.seeds, self.omegas, self.options)

    def settings(self) -> dict[str, Any]:
        return {"instances": list(self.instances), "variants": [v.label for v in self.variants],
                "seeds": list(self.seeds), "omegas": list(self.omegas), "baseline": self.baseline,
                "options": asdict(self.options), "run_timeout_s": self.run_timeout, "title": self.title}


_TOP_KEYS = {"title", "instances", "seeds", "omega", "baseline", "engine", "run_timeout", "options", "methods"}
_METHOD_KEYS = {"method", "label", "params", "grid"}


def load_experiment(path: str | Path) -> Experiment:
    """Read a TOML experiment file (format in ``docs/compare.md``); any mistake is one line naming it."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text())
    except OSError as exc:
        raise InputError(f"--config {str(p)!r}: cannot read it ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"--config {str(p)!r}: not valid TOML ({exc})") from None
    where = f"--config {p.name}"
    _no_unknown(doc, _TOP_KEYS, where)
    for key in ("instances", "seeds", "methods"):
        if key not in doc:
            raise InputError(f"{where}: '{key}' is missing")
    instances = doc["instances"]
    if isinstance(instances, str):
        instances = [x.strip() for x in instances.split(",")]
    if not isinstance(instances, list) or not all(isinstance(x, str) and x for x in instances):
        raise InputError(f"{where}: 'instances' is not a list of instance names")
    opts = doc.get("options", {})
    if not isinstance(opts, dict):
        raise InputError(f"{where}: 'options' is not a table")
    _no_unknown(opts, set(OPTION_FLAGS) | {"check"}, f"{where} [options]")
    engine = doc.get("engine", "builtin")
    if not isinstance(engine, str):
        raise InputError(f"{where}: 'engine' is not a name")
    try:
        options = RunOptions(**opts, engine=engine)
    except (TypeError, InputError) as exc:
        raise InputError(f"{where} [options]: {exc}") from None
    methods = doc["methods"]
    if not isinstance(methods, list) or not methods or not all(isinstance(m, dict) for m in methods):
        raise InputError(f"{where}: 'methods' is not a list of [[methods]] tables")
    variants: list[Variant] = []
    for k, m in enumerate(methods, 1):
        variants.extend(_method_entry(m, f"{where} [[methods]] #{k}"))
    timeout = doc.get("run_timeout", 1800.0)
    if not isinstance(timeout, (int, float)) or isinstance(timeout, bool) or not timeout > 0:
        raise InputError(f"{where}: 'run_timeout' {timeout!r} is not a positive number of seconds")
    baseline = doc.get("baseline", "gh")
    if baseline is not None and not isinstance(baseline, str):
        raise InputError(f"{where}: 'baseline' is not a variant label")
    return Experiment(
        instances=tuple(instances), variants=tuple(variants), seeds=tuple(parse_seeds(doc["seeds"])),
        omegas=tuple(parse_floats(doc.get("omega", 0.5), flag=f"{where}: omega", lo=0.0, hi=1.0)),
        options=options, baseline=baseline or None, run_timeout=float(timeout), title=str(doc.get("title", "")),
    )


def _no_unknown(table: Mapping[str, Any], known: set[str], where: str) -> None:
    import difflib

    for key in table:
        if key not in known:
            near = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(f"{where}: unknown key {key!r}{hint}")


def _method_entry(m: Mapping[str, Any], where: str) -> Iterator[Variant]:
    import itertools

    _no_unknown(m, _METHOD_KEYS, where)
    name = m.get("method")
    if not isinstance(name, str) or not name:
        raise InputError(f"{where}: 'method' is missing or not a name")
    params = m.get("params", {})
    grid = m.get("grid", {})
    if not isinstance(params, dict) or not isinstance(grid, dict):
        raise InputError(f"{where}: 'params' and 'grid' must be tables")
    for k, vals in grid.items():
        if not isinstance(vals, list) or not vals:
            raise InputError(f"{where}: grid {k!r} is not a non-empty list of values")
        if k in params:
            raise InputError(f"{where}: {k!r} is in both 'params' and 'grid'")
    label = m.get("label")
    if label is not None and not isinstance(label, str):
        raise InputError(f"{where}: 'label' is not text")
    names = list(grid)
    for combo in itertools.product(*(grid[k] for k in names)) if names else [()]:
        overrides = {**params, **dict(zip(names, combo, strict=True))}
        text = None
        if label is not None:
            try:
                text = label.format(**{k: _fmt(v) for k, v in overrides.items()})
            except (KeyError, IndexError, ValueError) as exc:
                raise InputError(f"{where}: label {label!r} names an unknown parameter ({exc})") from None
            if names and text == label:
                raise InputError(f"{where}: label {label!r} must name the grid's parameters, e.g. '{{{names[0]}}}'")
        try:
            yield variant(name, overrides, name=text)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None


def _fmt(v: Any) -> str:
    from rsopt.core.params import format_value

    return format_value(v)


# ---------------------------------------------------------------------------------------- the command
def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where SIGINT would be so that both stop a sweep the same way."""


def sweep(
    experiment: Experiment, out: Path, *, workers: int | None = None, scheduler: str | None = None,
    resume: bool = False, force: bool = False, command: str = "rsopt compare", progress: bool = True,
    figures: bool = True, preface: Callable[[pd.DataFrame], str] | None = None,
) -> tuple[pd.DataFrame, int]:
    """Run ``experiment`` into ``out`` and write its tables, report and figures.

    Returns the run table and the exit code: 0, or 130 / 143 when SIGINT / SIGTERM stopped the sweep
    (the finished runs are kept and tabulated; ``resume=True`` completes the sweep later).
    """
    from rsopt.experiment.report import report_markdown, write_figures

    specs = experiment.specs()
    for e in {s.engine for s in specs}:
        load_engine(e)
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise InputError(f"--workers {workers} is not >= 1")
    store = SweepStore(out)
    store.prepare(specs, experiment.settings(), resume=resume, force=force)
    records = finished_records(specs, store)
    bar = Progress(len(specs), len(records), enabled=progress)
    old = signal.getsignal(signal.SIGTERM)

    terminated: list[int] = []

    def _term(signum: int, frame: Any) -> None:
        terminated.append(signum)  # the simulator turns the interrupt into a partial run: remember why
        raise _Terminated()

    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        signal.signal(signal.SIGTERM, _term)
    code = 0
    try:
        run_sweep(specs, store, workers=workers, scheduler=scheduler, run_timeout=experiment.run_timeout,
                  progress=bar, records=records)
    except KeyboardInterrupt:
        code = 143 if terminated else 130
    finally:
        bar.close()
        if in_main:
            signal.signal(signal.SIGTERM, old)
    done = [records[s.key] for s in specs if s.key in records]
    runs, passengers = write_tables(store, done)
    if len(runs):
        if figures:
            write_figures(out, runs, passengers, experiment.baseline)
        text = report_markdown(runs, experiment.baseline, title=experiment.title or "Comparison",
                               command=command, versions=package_versions(), figures=figures,
                               preface=preface(runs) if preface is not None else "")
        if code:
            text += (f"\n**Partial:** the sweep was stopped after {len(done)} of {len(specs)} runs; "
                     "run the same command with `--resume` to finish it.\n")
        atomic_write(out / "report.md", text)
    return runs, code


def console_table(runs: pd.DataFrame, baseline: str | None) -> str:
    """A compact plain-text summary of every setting (what ``rsopt compare`` prints)."""
    from rsopt.experiment.report import method_table, paired_ratios, ratio_summary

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
