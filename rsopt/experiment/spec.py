"""What a sweep runs: one run's spec (:class:`RunSpec`), the grid of an experiment, and their names.

A run is an instance, a method variant, a seed, ω and the run options; everything that decides its
passenger outcomes is in its :meth:`RunSpec.identity`, whose hash is the run's key (the name of its
record on disk). :class:`Experiment` is the grid a sweep expands into specs. An instance is a shipped
one by name or a user's own network and trips (:class:`InstanceRef`, named by the files' content);
:func:`resolve_instance` builds either, in the sweep's process and in a worker alike.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import shlex
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from rsopt.core.errors import InputError
from rsopt.core.instances import InstanceLike, custom_instance, get_instance
from rsopt.core.methods import Variant
from rsopt.core.traveltimes import parse_travel_times
from rsopt.engines.base import RunOptions

#: RunOptions fields a sweep may set (with their ``rsopt run`` flags, for rerun commands and setting names).
OPTION_FLAGS = {
    "vehicles": "--vehicles", "capacity": "--capacity", "rate_per_min": "--rate", "end_time_s": "--end-time",
    "deliveries": "--deliveries", "warmup_s": "--warmup", "speed_factor_sigma": "--speed-factor-sigma",
    "measure": "--measure", "window_s": "--window", "drain_s": "--drain", "travel_times": "--travel-times",
    "max_wait_s": "--max-wait", "max_delay_s": "--max-delay",
}


#: The run options an experiment file's ``[options]`` may give as a list of values: one setting per value
#: (per combination, with several), each compared within itself, in the order given.
OPTION_GRID_KEYS = ("vehicles", "capacity", "rate_per_min", "max_wait_s", "max_delay_s")

#: How the option lists make settings: ``grid``, every combination of their values; ``one-at-a-time``,
#: a base point (the first value of every list) and, for each list, each of its other values with every
#: other option at the base (a star around the base point, as fleet-size, capacity and maximum-wait
#: tables are drawn: 1 + the sum of (length - 1) settings instead of the product of the lengths).
OPTION_DESIGNS = ("grid", "one-at-a-time")


def option_points(option_grid: Sequence[tuple[str, Sequence[Any]]], design: str = "grid") -> list[dict[str, Any]]:
    """The settings the option lists make (:data:`OPTION_DESIGNS`), each a dict of the options it sets, base first."""
    if design not in OPTION_DESIGNS:
        raise InputError(f"design {design!r} is not one of: {', '.join(OPTION_DESIGNS)}", param="design")
    names = [k for k, _ in option_grid]
    if design == "grid":
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*(v for _, v in option_grid))]
    base = {k: v[0] for k, v in option_grid}
    return [base] + [{**base, k: x} for k, values in option_grid for x in values[1:]]


#: The run options an ``[[instances]]`` table of an experiment file may set for its instance.
INSTANCE_OPTIONS = ("vehicles", "capacity", "rate_per_min", "end_time_s", "deliveries", "warmup_s", "max_wait_s",
                    "max_delay_s")


@dataclass(frozen=True)
class InstanceRef:
    """An instance of a sweep: a shipped one by name, or a user's own network and trips by their content.

    Attributes
    ----------
    name
        The shipped instance's name, or the label of the user's files (``custom:<stem>`` or the name
        an experiment file gives) in tables and setting names.
    network, trips
        Absolute paths of the user's network and trip files (``None`` for a shipped instance).
    digest
        The sha256 of the network file, then of the trip file: what identifies the instance, so that a
        changed file is another instance (another run key) and a worker never runs on the wrong file.
    settings
        Run options of this instance alone (an ``[[instances]]`` table's :data:`INSTANCE_OPTIONS`),
        as ``(name, value)`` pairs; they join the sweep's options in :func:`build_specs`.
    zones
        The absolute path of the taxi-zone file the trips' zone numbers are mapped with (its sha256 ends
        ``digest``); ``None`` without one.
    reading
        How the trips are read, those given of :data:`READING_KEYS` as ``(name, value)`` pairs.
    """

    name: str
    network: str | None = None
    trips: str | None = None
    digest: tuple[str, ...] = ()
    settings: tuple[tuple[str, Any], ...] = ()
    zones: str | None = None
    reading: tuple[tuple[str, Any], ...] = ()

    @property
    def user(self) -> bool:
        """Whether this is a user's own network (and trips) rather than a shipped instance."""
        return self.network is not None

    def options(self, options: RunOptions) -> RunOptions:
        """The sweep's ``options`` with this instance's own settings."""
        return replace(options, **dict(self.settings)) if self.settings else options

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "network": self.network, "trips": self.trips, "sha256": list(self.digest),
                "settings": dict(self.settings), **({"zones": self.zones} if self.zones else {}),
                **({"reading": dict(self.reading)} if self.reading else {})}


def times_files(options: RunOptions) -> list[str]:
    """The travel-time files a run reads: its model's, and the builtin engine's ``move_times``."""
    out = list(parse_travel_times(options.travel_times).files)
    out += [v for k, v in options.engine_options if k == "move_times"]
    return out


def _times_digest(path: str) -> str:
    try:
        return file_digests(path, None)[0]
    except InputError as exc:
        raise InputError(f"travel times file {exc}", param="travel_times") from None


#: How a user's trips are read (``rsopt run --trips-kind``, ``--zone-rule``, ``--zone-seed``;
#: ``rsopt.instances.tlc.match_trips``): part of the instance, so of its runs' keys when given.
READING_KEYS = ("trips_kind", "zone_rule", "zone_seed", "trips_window")
#: Their defaults: a setting at its default is not recorded, so that the keys of runs on files read as
#: before stay what they were.
READING_DEFAULTS: dict[str, Any] = {"trips_kind": None, "zone_rule": "random-edge", "zone_seed": 0,
                                    "trips_window": None}


def file_digests(network: str, trips: str | None, zones: str | None = None) -> tuple[str, ...]:
    """The sha256 of ``network`` and, when given, of ``trips`` and ``zones`` (hex), read in blocks."""
    out = []
    for path in (network, trips, zones):
        if path is None:
            continue
        h = hashlib.sha256()
        try:
            with open(path, "rb") as f:
                while block := f.read(1 << 20):
                    h.update(block)
        except OSError as exc:
            raise InputError(f"{path!r}: cannot read it ({exc.strerror})") from None
        out.append(h.hexdigest())
    return tuple(out)


def _build_settings(options: RunOptions) -> tuple[int, int, float | None]:
    """The fleet and rate a user's instance is built with, as ``rsopt run --network`` builds it."""
    return options.vehicles or 8, options.capacity or 4, options.rate_per_min


#: User instances built in this process, by files, content and build settings (as get_instance caches by name).
_BUILT: dict[tuple[Any, ...], InstanceLike] = {}


def _build_user(network: str, trips: str | None, options: RunOptions, zones: str | None = None,
                reading: Sequence[tuple[str, Any]] = ()) -> InstanceLike:
    vehicles, capacity, rate = _build_settings(options)
    extra = {**({"zones": zones} if zones else {}), **dict(reading)}
    return custom_instance(network, trips, vehicles=vehicles, capacity=capacity, rate_per_min=rate, **extra)


def user_instance(network: str | Path, trips: str | Path | None = None, *, options: RunOptions,
                  name: str | None = None, settings: Sequence[tuple[str, Any]] = (),
                  zones: str | Path | None = None, reading: Sequence[tuple[str, Any]] = ()) -> tuple[InstanceRef,
                                                                                                  InstanceLike]:
    """The reference of a user's network and trips, and the instance built from them.

    ``options`` are the run options the instance is run with (its own ``settings`` included): the
    fleet and rate it is built with come from them. Every problem of the files (missing, malformed,
    trips outside the map) raises here, as ``rsopt run --network`` does, before anything is written.
    """
    net = str(Path(network).absolute())
    trip = str(Path(trips).absolute()) if trips is not None else None
    zone = str(Path(zones).absolute()) if zones is not None else None
    reading = tuple(sorted((k, v) for k, v in reading if v != READING_DEFAULTS.get(k)))
    inst = _build_user(str(network), str(trips) if trips is not None else None, options,
                       str(zones) if zones is not None else None, reading)
    ref = InstanceRef(name or inst.name, net, trip, file_digests(net, trip, zone), tuple(settings), zone, reading)
    _BUILT[(net, trip, zone, reading, ref.digest, *_build_settings(options))] = inst
    return ref, inst


def resolve_instance(instance: str | InstanceRef, options: RunOptions) -> InstanceLike:
    """The instance a run uses: a shipped one by name, or a user's built from its files (once per process).

    A user's file whose content is no longer the one the sweep was planned with is refused
    (:class:`InputError`): its runs would not be the runs their keys name.
    """
    if isinstance(instance, str) or not instance.user:
        return get_instance(instance if isinstance(instance, str) else instance.name)
    assert instance.network is not None
    key = (instance.network, instance.trips, instance.zones, instance.reading, instance.digest,
           *_build_settings(options))
    if key not in _BUILT:
        found = file_digests(instance.network, instance.trips, instance.zones)
        if found != instance.digest:
            raise InputError(f"instance {instance.name}: its files changed since the sweep was planned "
                             "(run the sweep again to use the new files)")
        _BUILT[key] = _build_user(instance.network, instance.trips, options, instance.zones, instance.reading)
    return _BUILT[key]


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything that decides its passenger outcomes.

    ``instance`` is the instance's name (a user's files: their label); ``files`` the user's network
    and trips it stands for (:class:`InstanceRef`), ``None`` for a shipped instance.
    """

    instance: str
    variant: Variant
    seed: int
    omega: float
    options: RunOptions = field(default_factory=RunOptions)
    files: InstanceRef | None = None

    def __post_init__(self) -> None:
        if self.files is not None and (not self.files.user or self.files.name != self.instance):
            raise ValueError(f"RunSpec: files {self.files.name!r} are not those of instance {self.instance!r}")

    @property
    def engine(self) -> str:
        return self.options.engine

    @property
    def ref(self) -> str | InstanceRef:
        """What :func:`resolve_instance` builds this run's instance from."""
        return self.files if self.files is not None else self.instance

    def load_instance(self) -> InstanceLike:
        """This run's instance, built once per process."""
        return resolve_instance(self.ref, self.options)

    def identity(self) -> dict[str, Any]:
        """What the run's outcome depends on (the variant's label does not count)."""
        # Only the options that differ from the defaults: a new option with a default keeps old keys valid.
        default = RunOptions()
        opts = {f.name: getattr(self.options, f.name) for f in fields(RunOptions)
                if getattr(self.options, f.name) != getattr(default, f.name)}
        # The method's full resolved parameters, not only the overrides: a run of `rhc` made before
        # its preset changed is not a run of today's `rhc`.
        params = sorted((k, v) for k, v in self.variant.parameters.items())
        out = {
            "instance": self.instance, "method": self.variant.method,
            "overrides": [[k, v] for k, v in self.variant.overrides], "parameters": [[k, v] for k, v in params],
            "seed": self.seed, "omega": self.omega, "options": opts,
        }
        if self.files is not None:  # a user's files by their content (not their path); the fleet, rate and
            out["files_sha256"] = list(self.files.digest)  # stop rule they are built with are in the options
            if self.files.reading:
                out["reading"] = [[k, v] for k, v in self.files.reading]
        model = parse_travel_times(self.options.travel_times)
        if model.kind == "online":  # its full settings, not only those given: a default may change
            out["online"] = model.identity()
        times = times_files(self.options)
        if times:  # travel-time files by their content too
            out["times_sha256"] = [_times_digest(path) for path in times]
        return out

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
        if self.files is not None:
            where = ["--network", shlex.quote(str(self.files.network))]
            if self.files.trips is not None:
                where += ["--trips", shlex.quote(self.files.trips)]
            if self.files.zones is not None:
                where += ["--zones", shlex.quote(self.files.zones)]
            for k, v in self.files.reading:
                where += ["--" + k.replace("_", "-"), str(v)]
        else:
            where = ["--instance", self.instance]
        words = ["rsopt", "run", *where, "--method", self.variant.canonical,
                 "--seed", str(self.seed), "--omega", f"{self.omega:g}"]
        if self.engine != "builtin":
            words += ["--engine", self.engine]
        for k, v in self.options.engine_options:
            words += ["--engine-option", f"{k}={v}"]
        for flag, x in given_options(self.options):
            words += [flag, _word(x)]
        if self.options.check:
            words.append("--check")
        return " ".join(words + ["--out", out])

    def to_json(self) -> dict[str, Any]:
        out = {**self.identity(), "label": self.variant.label, "key": self.key, "setting": self.setting,
               "rerun": self.rerun_command()}
        if self.files is not None:
            out["files"] = self.files.to_json()
        return out


def given_options(options: RunOptions) -> list[tuple[str, float | str]]:
    """The run options that override the instance's settings, as (flag, value)."""
    out = []
    for name, flag in OPTION_FLAGS.items():
        v = getattr(options, name)
        if v is not None and not (name == "speed_factor_sigma" and v == 0) and not (name == "travel_times"
                                                                                  and v == "free"):
            out.append((flag, v))
    return out


def _word(value: float | str) -> str:
    return value if isinstance(value, str) else f"{value:g}"


def setting_name(instance: str, omega: float, options: RunOptions) -> str:
    """The name of a comparison: instance, engine and its options, ω, and the run options given."""
    parts = [instance]
    if options.engine != "builtin":
        parts.append(f"engine {options.engine}")
    parts += [f"{k}={v}" for k, v in options.engine_options]
    parts.append(f"omega {omega:g}")
    parts += [f"{flag.lstrip('-')} {_word(v)}" for flag, v in given_options(options)]
    if options.check:
        parts.append("check")
    return ", ".join(parts)


def parse_seeds(text: str | Sequence[int] | int) -> list[int]:
    """``"1,2,5"``, ``"1-10"``, ``"1-3,7"`` (or a TOML list) as a sorted list of distinct seeds.

    Errors name the parameter ``seeds`` (``InputError.param``).
    """
    if isinstance(text, bool):
        raise InputError(f"seeds {text!r} is not a list of seeds", param="seeds")
    if isinstance(text, int):
        return [text]
    if isinstance(text, (list, tuple)):
        items = list(text)
        if not all(isinstance(s, int) and not isinstance(s, bool) for s in items) or not items:
            raise InputError(f"seeds {items!r} are not a list of whole numbers", param="seeds")
        return _distinct_seeds(items, text)
    if not isinstance(text, str):
        raise InputError(f"seeds {text!r} are not a list of whole numbers or ranges", param="seeds")
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(-?\d+)(?:\s*-\s*(-?\d+))?", part)
        if not m:
            raise InputError(f"seeds {text!r}: {part!r} is not a seed or a range A-B", param="seeds")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if b < a:
            raise InputError(f"seeds {text!r}: the range {part!r} is empty", param="seeds")
        if b - a > 100_000:
            raise InputError(f"seeds {text!r}: the range {part!r} is too long", param="seeds")
        out.extend(range(a, b + 1))
    return _distinct_seeds(out, text)


def _distinct_seeds(seeds: Sequence[int], text: object) -> list[int]:
    """``seeds`` sorted; a seed below 0 or given twice is refused (it would be counted twice)."""
    negative = sorted({s for s in seeds if s < 0})
    if negative:
        raise InputError(f"seeds {text!r}: seed {negative[0]} is not an integer >= 0", param="seeds")
    twice = sorted({s for s in seeds if seeds.count(s) > 1}) if len(set(seeds)) < len(seeds) else []
    if twice:
        raise InputError(f"seeds {text!r}: seed {twice[0]} is given twice", param="seeds")
    return sorted(seeds)


def parse_floats(text: str | Sequence[float] | float, *, name: str, lo: float, hi: float) -> list[float]:
    """A comma-separated list of numbers in ``[lo, hi]`` (``omega`` ``"0.05,0.5,0.95"``).

    ``name`` is the parameter the list is for; errors begin with it (``InputError.param``).
    """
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
            raise InputError(f"{name} {text!r}: {p!r} is not a number", param=name) from None
        if not (math.isfinite(x) and lo <= x <= hi):
            raise InputError(f"{name} {text!r}: {p!r} is not in [{lo:g}, {hi:g}]", param=name)
        out.append(x)
    if not out:
        raise InputError(f"{name} is empty", param=name)
    twice = [x for x in dict.fromkeys(out) if out.count(x) > 1]
    if twice:
        raise InputError(f"{name} {text!r}: {twice[0]:g} is given twice", param=name)
    return out


def check_baseline(baseline: str, variants: Sequence[str]) -> None:
    """Refuse a reference variant that was asked for and is not in the sweep (its ratios would be missing)."""
    if baseline not in variants:
        raise InputError(f"baseline {baseline!r} is not a variant of the sweep (one of: {', '.join(variants)}; "
                         "'' for none)", param="baseline")


def build_specs(
    instances: Sequence[str | InstanceRef], variants: Sequence[Variant], seeds: Sequence[int],
    omegas: Sequence[float], options: RunOptions, option_grid: Sequence[tuple[str, Sequence[Any]]] = (),
    design: str = "grid",
) -> list[RunSpec]:
    """Every combination, in a fixed order (instance, ω, variant, seed); a setting given twice is refused.

    A repeated instance, variant, seed or ω would enter the paired comparison twice and narrow its
    interval on no new evidence. A user's instance (:class:`InstanceRef`) runs with ``options`` and
    its own settings; ``option_grid`` (``(name, values)`` pairs) makes one setting of every point of
    ``design`` (:func:`option_points`), after the instance (instance, point, ω, variant, seed).
    """
    labels = [v.label for v in variants]
    names = [i.name if isinstance(i, InstanceRef) else i for i in instances]
    named: tuple[tuple[str, list[str]], ...] = (
        ("method variant", labels), ("instance", names), ("seed", [str(s) for s in seeds]),
        ("omega", [f"{w:g}" for w in omegas]),
        *((name, [str(x) for x in values]) for name, values in option_grid))
    for what, items in named:
        dup = sorted({x for x in items if items.count(x) > 1})
        if len(dup) == 1:
            raise InputError(f"{what} {dup[0]} is given twice")
        if dup:
            raise InputError(f"{what}s {', '.join(dup)} are given twice")
    points = option_points(option_grid, design)
    n = len(instances) * len(points) * len(omegas) * len(variants) * len(seeds)
    if n > MAX_RUNS:
        raise InputError(f"the sweep has {n:,} runs, more than {MAX_RUNS:,}: split it into smaller sweeps")
    out = []
    for i in instances:
        ref = i if isinstance(i, InstanceRef) else InstanceRef(i)
        files = ref if ref.user else None
        for point in points:
            opts = ref.options(replace(options, **point) if point else options)
            out += [RunSpec(ref.name, v, s, w, opts, files) for w in omegas for v in variants for s in seeds]
    return out


#: The most runs one sweep may hold: far beyond any study here (the reproduce grid has 78), and small
#: enough that a typo in a grid (10^6 combinations) is refused at once instead of hanging for minutes.
MAX_RUNS = 20_000


@dataclass(frozen=True)
class Experiment:
    """What a sweep runs: instances, variants, seeds, ω values, run options, the reference method."""

    instances: tuple[str | InstanceRef, ...]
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
    #: Run options given as lists (:data:`OPTION_GRID_KEYS`): ``(name, values)``; every combination
    #: replaces those fields of ``options``, one setting each.
    option_grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    #: How ``option_grid`` makes settings (:data:`OPTION_DESIGNS`).
    option_design: str = "grid"

    def specs(self) -> list[RunSpec]:
        if self.explicit:
            return list(self.explicit)
        return build_specs(self.instances, self.variants, self.seeds, self.omegas, self.options, self.option_grid,
                           self.option_design)

    def settings(self) -> dict[str, Any]:
        instances = [i.to_json() if isinstance(i, InstanceRef) and i.user else str(getattr(i, "name", i))
                     for i in self.instances]
        return {"instances": instances, "variants": [v.label for v in self.variants],
                "seeds": list(self.seeds), "omegas": list(self.omegas), "baseline": self.baseline,
                "options": asdict(self.options), "run_timeout_s": self.run_timeout, "title": self.title,
                **({"option_grid": {k: list(v) for k, v in self.option_grid}} if self.option_grid else {}),
                **({"option_design": self.option_design} if self.option_design != "grid" else {})}
