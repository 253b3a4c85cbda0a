"""Parameters of the event-driven RHC controller (docs/formulation.md; reading codes A1-A31).

The objective's weights and bounds (``ω``, ``W_max``, ``Y_max``, ``T``) are *not* held here: they
live in :class:`rsopt.core.model.Objective`, the one source of truth the simulator and the metrics read
too, and the controller receives it in ``start(setup)``. :class:`RHCParams` holds only what is the
controller's own.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace
from typing import Any

from rsopt.core.errors import InputError
from rsopt.core.model import Objective
from rsopt.core.network import RoadNetwork
from rsopt.core.params import check_range
from rsopt.solvers.subproblem import RewardMode

DISCOUNT_MODES = ("exp", "none")


@dataclass(frozen=True)
class RHCParams:
    """The RHC controller's parameters, validated at construction.

    Parameters
    ----------
    mu
        Weight of the distance term in the travel value ``V`` (eq. 13-14); independent of ``ω`` (A14).
    D_m
        Distance normaliser ``D`` of the travel value, in meters (A8), in [1, 1e7] (no road network is
        wider than 10,000 km); ``None`` means the network's diameter (the paper's own definition, whose
        Ann Arbor value is 3000 m).
    theta
        Threshold ``Θ`` of the switching rule for new requests (eq. 28).
    gamma
        ``Γ`` of the relative responsibility function (eq. 22, A25); in ``[0, 0.5)``.
    b
        Size of a passenger's vehicle neighbourhood ``B_l`` (A24); ``b >= 2``.
    discount
        ``"exp"``: ``λ(Δ) = exp(-Δ/Λ)``; ``"none"``: ``λ ≡ 1`` (A29).
    discount_scale
        ``Λ`` in seconds, in [1, 604800] (a second to the longest run, a week); ``None`` means the
        objective's ``T`` (A29).
    reward_mode
        R2 (every vehicle's first target earns its reward, default) or R1 (only the earliest), A19.
    replan_on_zeta
        Whether node arrivals (ζ) are decision epochs (A1).
    sticky_target
        Keep a vehicle's current target in its active set when it is still feasible (A12).
    exclusive_future
        A21's other reading: a pickup chosen as one vehicle's first target leaves the future set of
        the vehicle that holds it in ``T_{k,q}``. Kept separable by charging the pair the discounted
        reward that pickup earns the holder (at the holder's direct arrival), so no passenger is
        counted twice. Off: the literal reading (only ``j``'s own target leaves ``T_{k,j}``).
    ride_charge
        A31's other reading: a planned pickup's own ride is charged. Every pickup, first target or in
        a future route, costs ``ride_charge·λ(τ − t_k)·μ_y·Ŷ_j`` in ``F``, ``τ`` its predicted time and
        ``Ŷ_j`` the mean direct ride of the passengers now on board the fleet over the vehicle's speed
        (``D/2`` when nobody is). 0 (default): the literal reading, pickups look free; in [0, 10] (a
        pickup charged far more than its ride looks worse than serving nobody: 1e300 served no one).
    promise_factor
        A rider's promised drop-off (docs/formulation.md, "Promised drop-offs"): a rider picked up at
        ``ρ_i`` is promised its drop-off by ``ρ_i + promise_factor·τ_i``, ``τ_i`` its direct trip on the
        controller's own travel times. A target that would break a promise is not admissible (the rule
        of the drop-off deadlines of the service guarantees, which it joins when those are on), and a
        rider past its promise allows its vehicle no new pickup until it is dropped. A factor of the
        trip, not a length of time, so it means the same on free-flow and on congested times. ``None``
        (default): the literal reading, no promise; else in [1, 100].
    reward_from_now
        The rewards (``r`` and the rewards of ``F``) count a passenger's time from ``t_k`` on: a pickup
        reached at ``τ`` earns ``μ_w(T − (τ − t_k))``, not ``μ_w(T − (τ − φ_i))``, and a drop-off alike with
        ``t_k`` for ``ρ_i`` (docs/formulation.md, "Rewards from now"). The time already waited or ridden
        is spent whatever the choice; counted, it makes the passenger who has waited longest the least
        rewarding to serve. Off: the literal reading.
    loaded_never_idle
        A vehicle with passengers on board has no IDLE option; one of its own drops is added to
        ``S_j`` when ``S_j`` has none, so it always has a target of its own. Off: the literal reading
        (``S_j ∪ {IDLE}`` for every vehicle).
    enum_limit
        Largest number of joint choices the enumeration solver may visit (``rhc-enum``).
    lexmin
        Ask the solver for the lexicographic-minimum optimal decision (docs/formulation.md, "Ties"); tests use it.
    """

    mu: float = 0.5
    D_m: float | None = 3000.0
    theta: float = 0.3
    gamma: float = 0.2
    b: int = 3
    discount: str = "exp"
    discount_scale: float | None = None
    reward_mode: RewardMode | str = RewardMode.R2
    replan_on_zeta: bool = True
    sticky_target: bool = False
    exclusive_future: bool = False
    ride_charge: float = 0.0
    promise_factor: float | None = None
    reward_from_now: bool = False
    loaded_never_idle: bool = False
    enum_limit: int = 2_000_000
    lexmin: bool = False

    def __post_init__(self) -> None:
        if not _real(self.mu) or not 0.0 <= self.mu <= 1.0:
            raise InputError(f"RHC mu {self.mu!r} is not in [0, 1]")
        if self.D_m is not None:
            check_range(self.D_m, 1.0, 1e7, what="RHC D_m", unit="m", param="D_m",
                        why="or none for the network's diameter; no road network is wider than 10,000 km")
        if not (_real(self.theta) and math.isfinite(self.theta) and self.theta >= 0):
            raise InputError(f"RHC theta {self.theta!r} is not a finite number >= 0")
        if not _real(self.gamma) or not 0.0 <= self.gamma < 0.5:
            raise InputError(f"RHC gamma {self.gamma!r} is not in [0, 0.5)")
        if not _integer(self.b) or self.b < 2:
            raise InputError(f"RHC b {self.b!r} is not an integer >= 2 (b = 1 makes every p zero)")
        object.__setattr__(self, "b", int(self.b))
        if self.discount not in DISCOUNT_MODES:
            raise InputError(f"RHC discount {self.discount!r} is not one of {', '.join(DISCOUNT_MODES)}")
        if self.discount_scale is not None:
            check_range(self.discount_scale, 1.0, 604800.0, what="RHC discount_scale", param="discount_scale",
                        why="or none for the objective's T; from a second to the longest run, a week")
        try:
            mode = RewardMode(self.reward_mode)
        except ValueError:
            raise InputError(
                f"RHC reward_mode {self.reward_mode!r} is not one of {', '.join(m.value for m in RewardMode)}"
            ) from None
        object.__setattr__(self, "reward_mode", mode)
        check_range(self.ride_charge, 0.0, 10.0, what="RHC ride_charge", unit="", param="ride_charge",
                    why="a pickup charged far more than its ride looks worse than serving nobody")
        if self.promise_factor is not None:
            check_range(self.promise_factor, 1.0, 100.0, what="RHC promise_factor", unit="", param="promise_factor",
                        why="or none for no promise; a factor of the rider's direct trip, at least the trip itself")
        for name in ("replan_on_zeta", "sticky_target", "exclusive_future", "reward_from_now", "loaded_never_idle",
                     "lexmin"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"RHC {name} {getattr(self, name)!r} is not true or false")
        if not _integer(self.enum_limit) or self.enum_limit < 1:
            raise InputError(f"RHC enum_limit {self.enum_limit!r} is not an integer >= 1")
        object.__setattr__(self, "enum_limit", int(self.enum_limit))

    @property
    def mode(self) -> RewardMode:
        """The reward mode as the enum (``reward_mode`` accepts its string value too)."""
        return RewardMode(self.reward_mode)

    def distance_scale(self, network: RoadNetwork) -> float:
        """``D`` in meters: ``D_m``, or the network's diameter when ``D_m`` is ``None``."""
        if self.D_m is not None:
            return float(self.D_m)
        if not network.diameter > 0:
            raise InputError(f"RHC D_m: network {network.name!r} has diameter 0, give D_m explicitly")
        return float(network.diameter)

    def discount_length(self, objective: Objective) -> float:
        """``Λ`` in seconds (``inf`` when the discount is off, so ``exp(-Δ/Λ) = 1``)."""
        if self.discount == "none":
            return math.inf
        return float(self.discount_scale) if self.discount_scale is not None else float(objective.horizon_T)

    def replace(self, **changes: Any) -> RHCParams:
        """A copy with some fields changed, validated again."""
        return replace(self, **changes)


def _real(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and not math.isnan(float(x))


def _integer(x: object) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


#: The literal readings (docs/formulation.md, "Reading codes"; ``RHCParams()`` exactly): methods ``rhc-paper``,
#: ``rhc-paper-enum`` and ``rhc-paper-milp``.
PAPER = RHCParams()

#: The readings chosen for ``rhc``, ``rhc-enum`` and ``rhc-milp``: the one place they are set. Chosen by
#: the held-out ablation of docs/ablation.md (tuning seeds 1-10 of aa-downtown, nyc-10x10, grid-11):
#: A21 ``exclusive_future``, A12 ``sticky_target``, a loaded vehicle never idles, Λ = 60 s (A29),
#: μ = 0.75 (A14); everything else as in ``PAPER``.
CHOSEN = RHCParams(mu=0.75, discount_scale=60.0, sticky_target=True, exclusive_future=True, loaded_never_idle=True)

#: Readings added after runs of ``rhc`` were recorded, each with its value that is the controller as it was
#: before: at that value a reading is left out of the parameters a run records (and so of its key), so
#: records made before it existed stay the runs of today's ``rhc``; any other value is recorded.
LATER_READINGS: dict[str, Any] = {"promise_factor": None, "reward_from_now": False}

#: Presets by name (``rsopt crosscheck --preset``).
PRESETS = {"rhc": CHOSEN, "rhc-paper": PAPER}


def preset(name: str) -> RHCParams:
    """The parameters of preset ``name`` (``rhc`` or ``rhc-paper``)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"RHC preset {name!r} unknown; known: {', '.join(sorted(PRESETS))}") from None
