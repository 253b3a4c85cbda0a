"""What a sweep runs: one run's spec (:class:`RunSpec`), the grid of an experiment, and their names.

A run is an instance, a method variant, a seed, ω and the run options; everything that decides its
passenger outcomes is in its :meth:`RunSpec.identity`, whose hash is the run's key (the name of its
record on disk). :class:`Experiment` is the grid a sweep expands into specs.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from rsopt.core.errors import InputError
from rsopt.core.methods import Variant
from rsopt.engines.base import RunOptions

#: RunOptions fields a sweep may set (with their ``rsopt run`` flags, for rerun commands and setting names).
OPTION_FLAGS = {
    "vehicles": "--vehicles", "capacity": "--capacity", "rate_per_min": "--rate", "end_time_s": "--end-time",
    "deliveries": "--deliveries", "warmup_s": "--warmup", "speed_factor_sigma": "--speed-factor-sigma",
    "measure": "--measure", "window_s": "--window", "drain_s": "--drain",
}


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
            words += [flag, _word(x)]
        if self.options.check:
            words.append("--check")
        return " ".join(words + ["--out", out])

    def to_json(self) -> dict[str, Any]:
        return {**self.identity(), "label": self.variant.label, "key": self.key, "setting": self.setting,
                "rerun": self.rerun_command()}


def given_options(options: RunOptions) -> list[tuple[str, float | str]]:
    """The run options that override the instance's settings, as (flag, value)."""
    out = []
    for name, flag in OPTION_FLAGS.items():
        v = getattr(options, name)
        if v is not None and not (name == "speed_factor_sigma" and v == 0):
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


def build_specs(
    instances: Sequence[str], variants: Sequence[Variant], seeds: Sequence[int], omegas: Sequence[float],
    options: RunOptions,
) -> list[RunSpec]:
    """Every combination, in a fixed order (instance, ω, variant, seed); a setting given twice is refused.

    A repeated instance, variant, seed or ω would enter the paired comparison twice and narrow its
    interval on no new evidence.
    """
    labels = [v.label for v in variants]
    for what, items in (("method variant", labels), ("instance", list(instances)),
                        ("seed", list(seeds)), ("omega", [f"{w:g}" for w in omegas])):
        dup = sorted({str(x) for x in items if items.count(x) > 1})
        if len(dup) == 1:
            raise InputError(f"{what} {dup[0]} is given twice")
        if dup:
            raise InputError(f"{what}s {', '.join(dup)} are given twice")
    n = len(instances) * len(omegas) * len(variants) * len(seeds)
    if n > MAX_RUNS:
        raise InputError(f"the sweep has {n:,} runs, more than {MAX_RUNS:,}: split it into smaller sweeps")
    return [RunSpec(i, v, s, w, options) for i in instances for w in omegas for v in variants for s in seeds]


#: The most runs one sweep may hold: far beyond any study here (the reproduce grid has 78), and small
#: enough that a typo in a grid (10^6 combinations) is refused at once instead of hanging for minutes.
MAX_RUNS = 20_000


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
