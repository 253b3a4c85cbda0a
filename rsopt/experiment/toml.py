"""Experiment files: a TOML description of a sweep (format in ``docs/compare.md``) read as an :class:`Experiment`.

Every mistake is one line that begins with the file's name and names the key
(``e.toml [options] vehicles 0: an impossible fleet ...``); the CLI says which option gave the file.
``instances`` is a list of shipped names, or ``[[instances]]`` tables of a user's own network and trips
(paths relative to the file's folder), each with its own fleet, rate and stop rule.
"""

from __future__ import annotations

import difflib
import itertools
import math
from collections.abc import Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from rsopt.core.errors import InputError
from rsopt.core.instances import get_instance, instance_names
from rsopt.core.methods import Variant, variant
from rsopt.core.params import format_value
from rsopt.engines.base import RunOptions, load_engine, stop_rule
from rsopt.experiment.spec import (
    INSTANCE_OPTIONS,
    MAX_RUNS,
    OPTION_DESIGNS,
    OPTION_FLAGS,
    OPTION_GRID_KEYS,
    READING_KEYS,
    Experiment,
    InstanceRef,
    check_baseline,
    option_points,
    parse_floats,
    parse_seeds,
    user_instance,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

_TOP_KEYS = {"title", "instances", "seeds", "omega", "baseline", "engine", "run_timeout", "options", "methods",
             "design"}
_METHOD_KEYS = {"method", "label", "params", "grid"}
_INSTANCE_KEYS = {"network", "trips", "zones", "name", *INSTANCE_OPTIONS, *READING_KEYS}


def load_experiment(path: str | Path) -> Experiment:
    """Read a TOML experiment file; any mistake is one :class:`InputError` line naming the file and the key."""
    p = Path(path)
    try:
        # utf-8-sig: a byte-order mark (as some editors write one) is not TOML's business.
        doc = tomllib.loads(p.read_text(encoding="utf-8-sig"))
    except IsADirectoryError:
        raise InputError(f"{str(p)!r}: a folder, not a file") from None
    except OSError as exc:
        raise InputError(f"{str(p)!r}: cannot read it ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{str(p)!r}: not valid TOML ({exc})") from None
    where = p.name
    _no_unknown(doc, _TOP_KEYS, where)
    for key in ("instances", "seeds", "methods"):
        if key not in doc:
            raise InputError(f"{where}: '{key}' is missing")
    instances = doc["instances"]
    if isinstance(instances, str):
        instances = [x.strip() for x in instances.split(",")]
    tables = isinstance(instances, list) and bool(instances) and all(isinstance(x, dict) for x in instances)
    if isinstance(instances, list) and not tables and any(isinstance(x, dict) for x in instances):
        raise InputError(f"{where}: 'instances' mixes names and [[instances]] tables: give one form (a "
                         "list of shipped names, or [[instances]] tables of your own files)")
    if not tables and (not isinstance(instances, list) or not all(isinstance(x, str) and x for x in instances)):
        raise InputError(f"{where}: 'instances' is not a list of instance names")
    if not instances:
        raise InputError(f"{where}: 'instances' is empty: name at least one instance")
    opts = doc.get("options", {})
    if not isinstance(opts, dict):
        raise InputError(f"{where}: 'options' is not a table")
    _no_unknown(opts, set(OPTION_FLAGS) | {"check"}, f"{where} [options]")
    engine = doc.get("engine", "builtin")
    if not isinstance(engine, str):
        raise InputError(f"{where}: 'engine' is not a name")
    try:
        load_engine(engine)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    design = doc.get("design", "grid")
    if design not in OPTION_DESIGNS:
        raise InputError(f"{where}: design {design!r} is not one of: {', '.join(OPTION_DESIGNS)}")
    grid, opts = _option_grid(opts, where)
    try:
        # The TOML keys of [options] are RunOptions' field names, which its messages begin with.
        options = RunOptions(**opts, engine=engine)
        for point in option_points(grid, design):  # every setting the lists make, now
            replace(options, **point)
    except InputError as exc:
        raise InputError(f"{where} [options] {exc}") from None
    except TypeError as exc:
        raise InputError(f"{where} [options]: {exc}") from None
    for name in [] if tables else instances:  # an unknown name, or an end time within its warm-up: one line now
        try:
            stop_rule(get_instance(name), options)
        except InputError as exc:
            raise InputError(f"{where} [options] {exc}" if exc.param else f"{where}: {exc}") from None
    methods = doc["methods"]
    if not isinstance(methods, list) or not methods or not all(isinstance(m, dict) for m in methods):
        raise InputError(f"{where}: 'methods' is not a list of [[methods]] tables")
    variants: list[Variant] = []
    # Counted before any variant is built: a grid of 10^6 combinations is refused at once.
    combos = sum(_grid_size(m) for m in methods)
    if combos > MAX_RUNS:
        raise InputError(f"{where}: the [[methods]] grids hold {combos:,} variants, more than a sweep's "
                         f"{MAX_RUNS:,} runs: split them into smaller sweeps")
    for k, m in enumerate(methods, 1):
        variants.extend(_method_entry(m, f"{where} [[methods]] #{k}"))
    timeout = doc.get("run_timeout", 1800.0)
    if not isinstance(timeout, (int, float)) or isinstance(timeout, bool) or not timeout > 0 or timeout != timeout:
        raise InputError(f"{where}: 'run_timeout' {timeout!r} is not a positive number of seconds")
    baseline = doc.get("baseline", "gh")
    if baseline is not None and not isinstance(baseline, str):
        raise InputError(f"{where}: 'baseline' is not a variant label")
    if "baseline" in doc and baseline:  # asked for: it must be one of the variants
        try:
            check_baseline(baseline, [v.label for v in variants])
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    try:
        seeds = parse_seeds(doc["seeds"])
        omegas = parse_floats(doc.get("omega", 0.5), name="omega", lo=0.0, hi=1.0)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    if tables:  # last: reading and matching the files takes a while, and every cheap mistake is told first
        refs: list[InstanceRef] = []
        for k, t in enumerate(instances, 1):
            ref = _instance_table(t, f"{where} [[instances]] #{k}", p.parent, opts, options)
            if ref.name in [r.name for r in refs]:
                raise InputError(f"{where} [[instances]] #{k}: instance {ref.name} is given twice (give each "
                                 "table its own 'name')")
            refs.append(ref)
        instances = refs
    return Experiment(
        instances=tuple(instances), variants=tuple(variants), seeds=tuple(seeds), omegas=tuple(omegas),
        options=options, baseline=baseline or None, run_timeout=float(timeout), title=str(doc.get("title", "")),
        option_grid=grid, option_design=design,
    )


def _option_grid(opts: Mapping[str, Any], where: str) -> tuple[tuple[tuple[str, tuple[Any, ...]], ...], dict[str, Any]]:
    """The ``[options]`` given as lists (:data:`OPTION_GRID_KEYS`), and the options with their first values
    in their place (to be checked as one); a list elsewhere, an empty one or a repeated value is one line."""
    grid: list[tuple[str, tuple[Any, ...]]] = []
    out = dict(opts)
    for k, v in opts.items():
        if not isinstance(v, list):
            continue
        if k not in OPTION_GRID_KEYS:
            raise InputError(f"{where} [options]: {k} is not a setting that may be a list (those that may: "
                             f"{', '.join(OPTION_GRID_KEYS)})")
        if not v:
            raise InputError(f"{where} [options]: {k} is an empty list")
        grid.append((k, tuple(v)))
        out[k] = v[0]
    n = math.prod(len(v) for _, v in grid)
    if n > MAX_RUNS:
        raise InputError(f"{where} [options]: the lists make {n:,} settings, more than a sweep's {MAX_RUNS:,} runs")
    return tuple(grid), out


def _instance_table(t: Mapping[str, Any], where: str, folder: Path, given: Mapping[str, Any],
                    options: RunOptions) -> InstanceRef:
    """An ``[[instances]]`` table: a user's network and trips, read, matched and checked now."""
    _no_unknown(t, _INSTANCE_KEYS, where)
    paths: dict[str, Path | None] = {}
    for key in ("network", "trips", "zones"):
        value = t.get(key)
        if key == "network" and value is None:
            raise InputError(f"{where}: 'network' is missing (the path of your network file)")
        if value is not None and (not isinstance(value, str) or not value.strip()):
            raise InputError(f"{where}: '{key}' is not a path")
        paths[key] = None if value is None else folder / value  # relative paths: from the file's folder
    name = t.get("name")
    if name is not None and (not isinstance(name, str) or not name.strip() or any(c in name for c in ",\r\n")):
        raise InputError(f"{where}: 'name' {name!r} is not a label (text without a comma or a line break)")
    shipped = {n.lower(): n for n in instance_names()}
    if isinstance(name, str) and name.strip().lower() in shipped:
        # Every table, run key and report row would call the user's files by the shipped instance's name.
        raise InputError(f"{where}: 'name' {name!r} is the name of the shipped instance "
                         f"{shipped[name.strip().lower()]}: give your files a name of their own")
    settings = {k: t[k] for k in INSTANCE_OPTIONS if k in t}
    both = sorted(set(settings) & set(given))
    if both:
        raise InputError(f"{where}: {both[0]!r} is given both here and in [options]: give it in one place")
    try:
        opts = RunOptions(**{**given, **settings}, engine=options.engine)
    except InputError as exc:
        raise InputError(f"{where} {exc}") from None
    except TypeError as exc:
        raise InputError(f"{where}: {exc}") from None
    network = paths["network"]
    assert network is not None
    reading = tuple((k, t[k]) for k in READING_KEYS if k in t)
    if (reading or paths["zones"] is not None) and paths["trips"] is None:
        raise InputError(f"{where}: {'zones' if paths['zones'] is not None else reading[0][0]} needs 'trips' "
                         "(the trip file it reads)")
    try:
        ref, inst = user_instance(network, paths["trips"], options=opts, name=name, settings=sorted(settings.items()),
                                  zones=paths["zones"], reading=reading)
        stop_rule(inst, opts)
    except InputError as exc:
        raise InputError(f"{where} {exc}" if exc.param else f"{where}: {exc}") from None
    return ref


def _grid_size(m: Any) -> int:
    """How many variants a [[methods]] table's grid expands to (1 without a grid; checked later)."""
    grid = m.get("grid", {}) if isinstance(m, dict) else {}
    if not isinstance(grid, dict):
        return 1
    return math.prod(len(v) if isinstance(v, list) else 1 for v in grid.values())


def _no_unknown(table: Mapping[str, Any], known: set[str], where: str) -> None:
    for key in table:
        if key not in known:
            # A key that begins a known one is its short form (`rate` for `rate_per_min`).
            near = difflib.get_close_matches(key, sorted(known), n=1) or [k for k in sorted(known)
                                                                         if k.startswith(f"{key}_")][:1]
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(f"{where}: unknown key {key!r}{hint}")


def _method_entry(m: Mapping[str, Any], where: str) -> Iterator[Variant]:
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
                text = label.format(**{k: format_value(v) for k, v in overrides.items()})
            except (KeyError, IndexError, ValueError) as exc:
                raise InputError(f"{where}: label {label!r} names an unknown parameter ({exc})") from None
            if names and text == label:
                raise InputError(f"{where}: label {label!r} must name the grid's parameters, e.g. '{{{names[0]}}}'")
        try:
            yield variant(name, overrides, name=text)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
