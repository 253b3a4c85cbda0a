"""One run of one method on one instance, and the files it leaves: the library behind ``rsopt run``."""

from __future__ import annotations

import json
import math
import os
import platform
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, replace
from importlib.metadata import PackageNotFoundError, entry_points, version
from pathlib import Path
from typing import Any, Protocol

import pandas as pd

from rsopt.errors import InputError
from rsopt.methods import make_policy, policy_parameters
from rsopt.metrics import passenger_table, summarize
from rsopt.model import Fleet, Objective, Policy, Requests
from rsopt.network import RoadNetwork
from rsopt.simulator import Monitor, RunResult, StopRule, simulate

ENGINE_GROUP = "rsopt.engines"
#: Bounds of the run options: far beyond any experiment of the paper, and small enough that a typo
#: (``--rate 1e6``) is refused at once instead of running for hours.
MAX_VEHICLES = 10_000
MAX_CAPACITY = 100
MAX_RATE_PER_MIN = 600.0
MAX_END_TIME_S = 7 * 86400.0
MAX_DELIVERIES = 1_000_000

VERSIONED = ("rsopt", "numpy", "scipy", "pandas", "networkx", "cvxpy", "highspy", "sumolib", "eclipse-sumo")


class InstanceLike(Protocol):
    """What a run needs of an instance (``instances.Instance`` provides it)."""

    name: str
    network: RoadNetwork
    rate_per_min: float
    warmup_s: float
    deliveries: int | None
    end_time_s: float | None

    def make_fleet(self, seed: int, vehicles: int | None = None, capacity: int | None = None) -> Fleet: ...

    def make_requests(
        self, seed: int, rate_per_min: float | None = None, until_s: float | None = None
    ) -> Requests: ...

    def summary(self) -> dict[str, Any]: ...


@dataclass(frozen=True)
class RunOptions:
    """Overrides of an instance's settings; ``None`` keeps the instance's own."""

    vehicles: int | None = None
    capacity: int | None = None
    rate_per_min: float | None = None
    end_time_s: float | None = None
    deliveries: int | None = None
    warmup_s: float | None = None
    speed_factor_sigma: float = 0.0
    check: bool = False
    engine: str = "builtin"
    #: Settings of the engine by name (``--engine-option name=value``), for example the sumo engine's.
    engine_options: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        for flag, whole in (("--vehicles", self.vehicles), ("--capacity", self.capacity),
                            ("--deliveries", self.deliveries)):
            if whole is not None and (isinstance(whole, bool) or not isinstance(whole, int)):
                raise InputError(f"{flag} {whole!r} is not a whole number")
        for flag, value in (("--rate", self.rate_per_min), ("--end-time", self.end_time_s),
                            ("--warmup", self.warmup_s), ("--speed-factor-sigma", self.speed_factor_sigma)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise InputError(f"{flag} {value!r} is not a number")
        if not isinstance(self.check, bool):
            raise InputError(f"check {self.check!r} is not true or false")
        if self.vehicles is not None and self.vehicles < 1:
            raise InputError(f"--vehicles {self.vehicles}: an impossible fleet (at least one vehicle is needed)")
        if self.vehicles is not None and self.vehicles > MAX_VEHICLES:
            raise InputError(f"--vehicles {self.vehicles} is more than {MAX_VEHICLES} vehicles")
        if self.capacity is not None and self.capacity < 1:
            raise InputError(f"--capacity {self.capacity} is not >= 1")
        if self.capacity is not None and self.capacity > MAX_CAPACITY:
            raise InputError(f"--capacity {self.capacity} is more than {MAX_CAPACITY} seats per vehicle")
        if self.rate_per_min is not None and not (math.isfinite(self.rate_per_min) and self.rate_per_min > 0):
            raise InputError(f"--rate {self.rate_per_min} is not a positive number of requests per minute")
        if self.rate_per_min is not None and self.rate_per_min > MAX_RATE_PER_MIN:
            raise InputError(f"--rate {self.rate_per_min:g} is more than {MAX_RATE_PER_MIN:g} requests per minute "
                             "(the shipped instances have 3-15/min)")
        if self.end_time_s is not None and not (math.isfinite(self.end_time_s) and self.end_time_s > 0):
            raise InputError(f"--end-time {self.end_time_s} is not a positive number of seconds")
        if self.end_time_s is not None and self.end_time_s > MAX_END_TIME_S:
            raise InputError(f"--end-time {self.end_time_s:g} s is more than {MAX_END_TIME_S:g} s (7 days)")
        if self.deliveries is not None and self.deliveries < 1:
            raise InputError(f"--deliveries {self.deliveries} is not >= 1")
        if self.deliveries is not None and self.deliveries > MAX_DELIVERIES:
            raise InputError(f"--deliveries {self.deliveries} is more than {MAX_DELIVERIES}")
        if self.warmup_s is not None and not (math.isfinite(self.warmup_s) and self.warmup_s >= 0):
            raise InputError(f"--warmup {self.warmup_s} is not a number of seconds >= 0")
        if self.warmup_s is not None and self.warmup_s > MAX_END_TIME_S:
            raise InputError(f"--warmup {self.warmup_s:g} s is more than {MAX_END_TIME_S:g} s (7 days)")
        if self.end_time_s is not None and self.warmup_s is not None and self.warmup_s >= self.end_time_s:
            raise InputError(f"--warmup {self.warmup_s:g} s is not before --end-time {self.end_time_s:g} s")
        if not (math.isfinite(self.speed_factor_sigma) and self.speed_factor_sigma >= 0):
            raise InputError(f"--speed-factor-sigma {self.speed_factor_sigma} is not a number >= 0")


def stop_rule(instance: InstanceLike, opts: RunOptions) -> StopRule:
    """The instance's stop rule with the options' overrides (an explicit end time wins over deliveries)."""
    warmup = instance.warmup_s if opts.warmup_s is None else opts.warmup_s
    if opts.warmup_s is None and opts.end_time_s is not None and warmup >= opts.end_time_s:
        # The instance's warm-up is not shortened behind the user's back: it changes what is measured.
        raise InputError(f"--end-time {opts.end_time_s:g} s ends within {instance.name}'s {warmup:g} s warm-up: "
                         f"use a later --end-time or also pass --warmup (e.g. --warmup 0)")
    if opts.end_time_s is not None or opts.deliveries is not None:
        return StopRule(end_time=opts.end_time_s, deliveries=opts.deliveries, warmup=warmup)
    return StopRule(end_time=instance.end_time_s, deliveries=instance.deliveries, warmup=warmup)


class Engine(Protocol):
    """What moves the vehicles: the built-in discrete-event kernel or a co-simulation.

    Engines are entry points of the group ``rsopt.engines``; each takes the run's inputs and the same
    policy object and returns a :class:`RunResult` built from the same event log, so that the run
    files and the metrics come from the same code whichever engine moved the vehicles.
    """

    def __call__(
        self, instance: InstanceLike, fleet: Fleet, requests: Requests, policy: Policy, objective: Objective, *,
        stop: StopRule, seed: int, opts: RunOptions, monitor: Monitor | None,
    ) -> RunResult: ...


def builtin_engine(
    instance: InstanceLike, fleet: Fleet, requests: Requests, policy: Policy, objective: Objective, *,
    stop: StopRule, seed: int, opts: RunOptions, monitor: Monitor | None,
) -> RunResult:
    """The built-in discrete-event engine (:mod:`rsopt.simulator`)."""
    return simulate(
        instance.network, fleet, requests, policy, objective, stop=stop, seed=seed, check=opts.check,
        speed_factor_sigma=opts.speed_factor_sigma, monitor=monitor,
    )


def engine_names() -> list[str]:
    return sorted({ep.name for ep in entry_points(group=ENGINE_GROUP)})


def load_engine(name: str) -> Engine:
    """The engine called ``name``; an unknown one is an :class:`InputError` listing the known ones."""
    found = [ep for ep in entry_points(group=ENGINE_GROUP) if ep.name == name]
    if not found:
        raise InputError(f"--engine {name!r} is unknown; known: {', '.join(engine_names())}")
    try:
        return found[0].load()
    except ImportError as exc:
        raise InputError(f"--engine {name!r} cannot be loaded: {exc}") from None


def demand_until(instance: InstanceLike, opts: RunOptions) -> float:
    """How far ahead demand is generated for the stop rule of ``opts``."""
    stop = stop_rule(instance, opts)
    # Enough demand for the stop rule: up to the end time; for a delivery target, 4 h after the warm-up
    # or three times the time the target takes to arrive at the demand's rate, whichever is longer.
    if stop.end_time is not None:
        return stop.end_time
    rate = opts.rate_per_min or instance.rate_per_min
    need = 3 * 60.0 * (stop.deliveries or 0) / rate if rate > 0 else 0.0
    return min(stop.time_limit, stop.warmup + max(4 * 3600.0, need))


def run(
    instance: InstanceLike, method: str, *, seed: int, objective: Objective, opts: RunOptions | None = None,
    overrides: Mapping[str, Any] | None = None, monitor: Monitor | None = None,
) -> RunResult:
    """Simulate ``method`` (its parameters changed by ``overrides``) on ``instance``.

    The same arguments give the same passenger outcomes. ``monitor`` observes the run after every
    batch of events (progress, a wall-time limit); it never changes it.
    """
    opts = opts or RunOptions()
    stop = stop_rule(instance, opts)
    engine = load_engine(opts.engine)
    policy = make_policy(method, overrides)
    fleet = instance.make_fleet(seed, vehicles=opts.vehicles, capacity=opts.capacity)
    requests = instance.make_requests(seed, rate_per_min=opts.rate_per_min, until_s=demand_until(instance, opts))
    result = engine(instance, fleet, requests, policy, objective, stop=stop, seed=seed, opts=opts, monitor=monitor)
    return replace(result, method_parameters=policy_parameters(policy), engine=opts.engine)


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, text: str) -> None:
    """Write via a temporary file and a rename, so a crash never leaves half a file behind."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise InputError(f"--out {str(path.parent)!r}: cannot write {path.name} ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise InputError(f"--out {str(path.parent)!r}: cannot write {path.name} ({exc.strerror})") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_out(out: Path, *, force: bool = False) -> None:
    """Check, without creating anything, that ``out`` can take a run's files.

    A folder that holds a finished run (``summary.json``) is refused unless ``force`` is given.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r}: cannot write there (a file, not a folder)")
    if (out / "summary.json").exists() and not force:
        raise InputError(f"--out {str(out)!r} holds a run already (summary.json): add --force to replace it, "
                         "or give another folder")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"--out {str(out)!r}: cannot write there ({str(parent)!r} is a file)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"--out {str(out)!r}: cannot write there ({str(parent)!r} is not writable)")


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary name next to ``path`` for a writer that needs a file name (figures, ``.npz``).

    The file becomes ``path`` by a rename when the block ends without an error, so that a crash or a
    SIGKILL leaves either the old file or the new one, never half of one.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def prepare_out(out: Path) -> Path | None:
    """Create the output folder and check it is writable, before any simulation time is spent.

    Returns the outermost folder this call created (to remove if the command then fails), or ``None``.
    """
    created = None
    top = out
    while not top.exists():
        created, top = top, top.parent
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".rsopt-probe-")
        probe.close()
    except OSError as exc:
        raise InputError(f"--out {str(out)!r}: cannot write there ({exc.strerror})") from None
    return created


def write_run(
    out: Path, result: RunResult, *, instance: InstanceLike, method: str, objective: Objective,
    opts: RunOptions, write_events: bool = False,
) -> dict[str, Any]:
    """Write ``passengers.csv``, ``decisions.csv`` and ``summary.json`` (and ``events.csv``) to ``out``.

    Returns the summary. Wall-clock numbers are only in ``decisions.csv``'s ``wall_s`` column and the
    summary's ``"wall"`` object; everything else is a function of the inputs and the seed.
    """
    prepare_out(out)
    passengers = passenger_table(result)
    summary = summarize(result, passengers)
    summary["parameters"] = {
        "instance": instance.name,
        "method": method,
        "seed": result.seed,
        "omega": objective.omega,
        "W_max_s": objective.w_max,
        "Y_max_s": objective.y_max,
        "T_s": objective.horizon_T,
        "vehicles": len(result.fleet),
        "capacity": sorted({int(c) for c in result.fleet.capacity}),
        "speed_mps": sorted({float(s) for s in result.fleet.speed}),
        "requests_generated": len(result.requests),
        "demand_source": result.requests.source,
        "stop": {"end_time_s": result.stop.end_time, "deliveries": result.stop.deliveries,
                 "warmup_s": result.stop.warmup},
        "speed_factor_sigma": opts.speed_factor_sigma,
        "check": opts.check,
        "engine": result.engine,
        "method_parameters": result.method_parameters,
    }
    summary["instance"] = instance.summary()
    summary["versions"] = package_versions()
    _atomic_write(out / "passengers.csv", passengers.to_csv(index=False, float_format="%.6f", lineterminator="\n"))
    _atomic_write(out / "decisions.csv", _decisions_csv(result.decisions))
    if write_events:
        _atomic_write(out / "events.csv", result.events.to_csv(index=False, float_format="%.6f",
                                                              lineterminator="\n"))
    else:  # an events.csv of an earlier run in this folder would not belong to this one
        (out / "events.csv").unlink(missing_ok=True)
    _atomic_write(out / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
    return summary


def _decisions_csv(d: pd.DataFrame) -> str:
    return d.to_csv(index=False, float_format="%.9g", lineterminator="\n")


def _json_default(o: Any) -> Any:
    if hasattr(o, "item"):
        return o.item()
    if isinstance(o, (set, frozenset, tuple)):
        return list(o)
    return str(o)
