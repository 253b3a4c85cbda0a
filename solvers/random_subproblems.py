"""Random valid subproblems for the solver conformance suite and the benchmark, and a case file format.

Two generators, both driven by an explicit ``numpy.random.Generator``:

- :func:`random_subproblem` draws small subproblems (enumeration must stay cheap) from one of the
  :data:`PROFILES`, which cover the edge cases the solvers must get right: one vehicle, vehicles
  without options, all vehicles full (drops only), many exact ties, values of very different
  magnitude, negative coefficients, ``τ̂`` ties across vehicles (the R1 order ≺ then falls back
  to the vehicle index) and vehicles without IDLE (``no_idle``).
- :func:`fleet_subproblem` draws a subproblem shaped like an RHC epoch of a large fleet: vehicles and
  waiting passengers scattered over a plane of constant density, each vehicle with 1 to 6 options
  among its own drops and the nearest pickups, so pickups are shared among nearby vehicles. With
  ``deadlines`` the options are cut as rhc's service guarantees cut its targets (a pickup reached
  after its deadline, or one that a rider's drop-off deadline does not leave time for, is no option),
  so vehicles with only drops, or only IDLE, and pickups with one contender are common.

Subproblems captured from simulated states are stored with :func:`save_cases` and read back with
:func:`load_cases`; the conformance suite runs every file it finds in ``tests/data/subproblems/``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from rsopt.core.errors import InputError
from rsopt.experiment.files import atomic_path
from rsopt.solvers.subproblem import RewardMode, Subproblem

#: An option as ``(kind, passenger, r, F, tau)``: kind 0 = drop, 1 = pick.
Option = tuple[int, int, float, float, float]

PROFILES = (
    "general",
    "one_vehicle",
    "no_options",
    "all_full",
    "ties",
    "scale",
    "tau_ties",
    "negative",
    "no_idle",
)


def subproblem_from_options(
    options: Sequence[Iterable[Option]],
    *,
    reward_mode: RewardMode | str = RewardMode.R2,
    vehicles: Sequence[int] | None = None,
    idle: Sequence[bool] | None = None,
) -> Subproblem:
    """Build a :class:`Subproblem` from each vehicle's list of options, in any order.

    Parameters
    ----------
    options
        One list per vehicle (in vehicle order) of ``(kind, passenger, r, F, tau)`` tuples.
    reward_mode
        R1 or R2.
    vehicles
        Vehicle ids, ascending; ``0..len(options)-1`` if omitted.
    idle
        Per vehicle, whether IDLE is an option (all if omitted).
    """
    rows: list[tuple[int, int, int, float, float, float]] = []
    for j, opts in enumerate(options):
        for kind, passenger, r, F, tau in opts:
            rows.append((j, int(kind), int(passenger), float(r), float(F), float(tau)))
    rows.sort(key=lambda row: row[:3])
    ids = np.arange(len(options)) if vehicles is None else np.asarray(vehicles, dtype=np.int64)
    if len(ids) != len(options):
        raise InputError("subproblem_from_options: vehicles and options differ in length")
    cols = list(zip(*rows, strict=True)) if rows else [()] * 6
    return Subproblem(
        vehicles=ids,
        pair_vehicle=np.array(cols[0], dtype=np.int64),
        pair_kind=np.array(cols[1], dtype=np.int64),
        pair_passenger=np.array(cols[2], dtype=np.int64),
        r=np.array(cols[3], dtype=np.float64),
        F=np.array(cols[4], dtype=np.float64),
        tau=np.array(cols[5], dtype=np.float64),
        reward_mode=RewardMode(reward_mode),
        idle=None if idle is None else np.array(idle, dtype=bool),
    )


def random_subproblem(
    rng: np.random.Generator,
    *,
    profile: str | None = None,
    reward_mode: RewardMode | str | None = None,
    max_vehicles: int = 4,
    max_waiting: int = 5,
    max_picks: int = 3,
) -> Subproblem:
    """A small random subproblem drawn from one of :data:`PROFILES` (random if ``profile`` is None).

    With the defaults a subproblem has at most ``(max_picks + 2 + 1) ** max_vehicles`` joint choices,
    cheap for enumeration.
    """
    if profile is None:
        profile = str(rng.choice(PROFILES))
    if profile not in PROFILES:
        raise InputError(f"random_subproblem: unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    if max_vehicles < 1 or max_waiting < 0 or max_picks < 0:
        raise InputError("random_subproblem: max_vehicles must be >= 1, max_waiting and max_picks >= 0")
    mode = RewardMode(reward_mode) if reward_mode is not None else RewardMode(rng.choice(["r1", "r2"]))
    n_veh = 1 if profile == "one_vehicle" else int(rng.integers(1, max_vehicles + 1))
    n_wait = int(rng.integers(0, max_waiting + 1))
    # Ties need few distinct values; "tau_ties" draws one τ̂ per target so vehicles share it.
    tie_values = np.array([0.0, 1.0, 2.0, 2.5, 4.0])
    target_tau = rng.choice([5.0, 10.0, 15.0], size=n_wait + 100 * (n_veh + 1))

    def coef() -> tuple[float, float]:
        if profile == "ties":
            return float(rng.choice(tie_values)), float(rng.choice(tie_values))
        if profile == "scale":
            scale = 10.0 ** rng.choice([-6, -3, 0, 3, 6])
            return float(scale * rng.random()), float(scale * rng.random() * 3)
        if profile in ("negative", "no_idle"):
            return float(rng.normal(0.5, 2.0)), float(rng.normal(0.0, 2.0))
        return float(rng.uniform(0.0, 5.0)), float(rng.uniform(0.0, 10.0) * (rng.random() < 0.8))

    def tau(target: int) -> float:
        if profile == "tau_ties":
            return float(target_tau[target])
        if profile == "ties":
            return float(rng.choice([1.0, 2.0, 3.0]))
        return float(np.round(rng.uniform(1.0, 100.0), 3))

    options: list[list[Option]] = []
    onboard_id = 100  # onboard passengers never wait, so their ids are kept apart from waiting ones
    for _ in range(n_veh):
        opts: list[Option] = []
        empty = profile == "no_options" and rng.random() < 0.5
        full = profile == "all_full" or rng.random() < 0.2
        n_drops = 0 if empty else int(rng.integers(0, 3 if profile != "all_full" else 4))
        for _d in range(n_drops):
            opts.append((0, onboard_id, *coef(), tau(n_wait + onboard_id)))
            onboard_id += 1
        if not (empty or full) and n_wait:
            k = int(rng.integers(0, min(max_picks, n_wait) + 1))
            for i in rng.choice(n_wait, size=k, replace=False):
                opts.append((1, int(i), *coef(), tau(int(i))))
        options.append(opts)
    gaps = rng.integers(1, 4, size=n_veh)
    # "no_idle": vehicles with a drop lose IDLE half the time (loaded_never_idle), so must take a pair.
    idle = [not (profile == "no_idle" and any(o[0] == 0 for o in opts) and rng.random() < 0.5) for opts in options]
    return subproblem_from_options(options, reward_mode=mode, vehicles=(np.cumsum(gaps) + 10).tolist(), idle=idle)


def fleet_subproblem(
    rng: np.random.Generator,
    n_vehicles: int,
    *,
    reward_mode: RewardMode | str = RewardMode.R2,
    capacity: int = 4,
    max_options: int = 6,
    speed: float = 10.0,
    loaded_never_idle: bool = False,
    deadlines: bool = False,
) -> Subproblem:
    """A subproblem shaped like one RHC epoch of a fleet of ``n_vehicles``.

    Vehicles and ``1..3 x n_vehicles`` waiting passengers lie on a square of constant density (one
    vehicle per 0.5 km²); each vehicle has 1 to ``max_options`` options: drops of its onboard passengers
    (loads uniform in ``0..capacity``) and, unless full, pickups of the nearest waiting passengers, so
    that nearby vehicles compete for the same pickups. ``τ̂`` is distance over ``speed`` (m/s); the
    rewards follow the controller's shape (``μ (T - age)``, future rewards a discounted sum of a few).
    With ``loaded_never_idle`` a vehicle with a drop among its options has no IDLE.

    With ``deadlines`` every waiting passenger has a pickup deadline and every rider a drop-off slack
    (both uniform in 0-300 s from now); a pickup is an option only if ``τ̂`` is within its passenger's
    deadline and within the least slack of the vehicle's riders (the time it leaves them), as rhc's
    admissible targets are (:mod:`rsopt.solvers.rhc.context`); drops always stay. Without it the draws are
    those of before, number for number.
    """
    if n_vehicles < 1:
        raise InputError("fleet_subproblem: n_vehicles must be >= 1")
    side = np.sqrt(n_vehicles * 0.5e6)  # meters
    n_wait = int(round(rng.uniform(1.0, 3.0) * n_vehicles))
    veh_xy = rng.uniform(0, side, size=(n_vehicles, 2))
    wait_xy = rng.uniform(0, side, size=(n_wait, 2))
    wait_age = rng.uniform(0, 900, size=n_wait)
    mu, horizon = 0.5 / 2820, 18000.0
    pick_deadline = rng.uniform(0, 300, size=n_wait) if deadlines else np.full(n_wait, np.inf)

    def future() -> float:
        # Up to capacity - 1 later targets, each worth about one discounted reward.
        return float(rng.uniform(0.0, capacity - 1) * mu * horizon * np.exp(-rng.uniform(0, 1800) / horizon))

    options: list[list[Option]] = []
    onboard_id = n_wait
    for j in range(n_vehicles):
        load = int(rng.integers(0, capacity + 1))
        k = int(rng.integers(1, max_options + 1))
        n_drops = min(load, k)
        opts: list[Option] = []
        for _ in range(n_drops):
            t = float(np.round(rng.uniform(30, 900), 3))
            opts.append((0, onboard_id, mu * (horizon - rng.uniform(0, 600) - t), future(), t))
            onboard_id += 1
        n_picks = 0 if load >= capacity else min(k - n_drops, n_wait)
        slack = float(rng.uniform(0, 300, size=load).min(initial=np.inf)) if deadlines else np.inf
        if n_picks:
            d = np.abs(wait_xy - veh_xy[j]).sum(axis=1)  # Manhattan-like street distance
            near = np.argsort(d, kind="stable")[:n_picks]
            for i in near:
                t = float(np.round(d[i] / speed, 3))
                if t <= min(pick_deadline[i], slack):
                    opts.append((1, int(i), mu * (horizon - wait_age[i] - t), future(), t))
        options.append(opts)
    idle = [not (loaded_never_idle and any(o[0] == 0 for o in opts)) for opts in options]
    return subproblem_from_options(options, reward_mode=reward_mode, idle=idle)


_FIELDS = ("pair_vehicle", "pair_kind", "pair_passenger", "r", "F", "tau")


def save_cases(path: str | Path, problems: Sequence[Subproblem]) -> None:
    """Write subproblems to one ``.npz`` file (arrays concatenated, with offsets)."""
    arrays: dict[str, np.ndarray] = {
        "vehicles": np.concatenate([p.vehicles for p in problems]) if problems else np.zeros(0, np.int64),
        "vehicle_offsets": np.cumsum([0] + [p.n_vehicles for p in problems]),
        "pair_offsets": np.cumsum([0] + [p.n_pairs for p in problems]),
        "reward_mode": np.array([p.reward_mode.value for p in problems], dtype="U2"),
        "idle": np.concatenate([p.options > p.pair_count for p in problems]) if problems else np.zeros(0, bool),
    }
    for name in _FIELDS:
        parts = [getattr(p, name) for p in problems]
        arrays[name] = np.concatenate(parts) if parts else np.zeros(0)
    with atomic_path(Path(path)) as tmp, open(tmp, "wb") as fh:  # never half a file (SIGKILL)
        np.savez_compressed(fh, allow_pickle=False, **arrays)


def load_cases(path: str | Path) -> list[Subproblem]:
    """Read subproblems written by :func:`save_cases`."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a subproblem case file ({exc})") from None
    with data:
        missing = {"vehicles", "vehicle_offsets", "pair_offsets", "reward_mode", *_FIELDS} - set(data.files)
        if missing:
            raise InputError(f"{path}: subproblem case file lacks {', '.join(sorted(missing))}")
        vo, po = data["vehicle_offsets"], data["pair_offsets"]
        out = []
        for c, mode in enumerate(data["reward_mode"]):
            pairs = slice(int(po[c]), int(po[c + 1]))
            fields = {name: data[name][pairs] for name in _FIELDS}
            veh = slice(int(vo[c]), int(vo[c + 1]))
            out.append(
                Subproblem(
                    vehicles=data["vehicles"][veh],
                    reward_mode=RewardMode(str(mode)),
                    # Files written before vehicles could lack IDLE have no "idle": every vehicle may idle.
                    idle=data["idle"][veh] if "idle" in data.files else None,
                    **fields,
                )
            )
    return out
