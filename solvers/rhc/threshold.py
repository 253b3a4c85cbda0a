"""The threshold rule for new requests (eq. 28, A2-A4): the epochs that do not run the full solve."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rsopt.core.model import Stop, StopKind
from rsopt.core.tolerance import tolerance
from rsopt.solvers.rhc.context import Context
from rsopt.solvers.rhc.values import drop_bonus, pick_bonus


@dataclass(frozen=True)
class ThresholdStep:
    """The threshold rule for one new passenger: the best vehicle, its ``Δ``, and whether it switched."""

    passenger: int
    vehicle: int  # vehicle id of the largest Δ, -1 when no vehicle can pick
    delta: float
    switched: bool
    deltas: dict[int, float]


def threshold_rule(
    ctx: Context, passengers: Sequence[int], theta: float
) -> tuple[list[ThresholdStep], dict[int, Stop]]:
    """Eq. 28 (A2-A4) for new passengers in ascending id, one after the other.

    For each vehicle that can pick and reach ``o_i``,
    ``Δ_j = V̄_{pick i,j}(x_j, t_k) − V̄_{u_j,j}(x_j, t_k)`` with ``V̄_IDLE = 0``; the largest ``Δ``
    (ties: lowest id) switches its vehicle to ``pick i`` when it exceeds ``Θ``. Later passengers see
    the controls set for earlier ones.

    Returns
    -------
    The steps, and the new targets by vehicle id (only the vehicles that switched).
    """
    t = ctx.t
    a = ctx.n_vehicles
    vpick = ctx.age_w(t)[None, :] + ctx.prox(ctx.d_vw) + pick_bonus(ctx, t) if a else np.zeros((0, 0))
    vdrop = ctx.age_o(t) + ctx.prox(ctx.d_vo) + drop_bonus(ctx, t)
    targets: list[Stop | None] = list(ctx.veh_target)
    changed: dict[int, Stop] = {}
    steps: list[ThresholdStep] = []

    def current_value(k: int) -> float:
        u = targets[k]
        if u is None:
            return 0.0
        if u.kind is StopKind.PICK:
            row = ctx.wait_row.get(int(u.passenger), -1)
            return float(vpick[k, row]) if row >= 0 else 0.0
        row = ctx.onb_row.get(int(u.passenger), -1)
        return float(vdrop[row]) if row >= 0 and int(ctx.onb_veh[row]) == k else 0.0

    for i in sorted(int(x) for x in passengers):
        w = ctx.wait_row.get(i, -1)
        if w < 0:
            continue
        deltas: dict[int, float] = {}
        best_k, best = -1, -math.inf
        for k in range(a):
            if not ctx.can_pick[k] or not math.isfinite(float(ctx.d_vw[k, w])):
                continue
            dlt = float(vpick[k, w]) - current_value(k)
            deltas[int(ctx.veh_id[k])] = dlt
            if dlt > best + tolerance(best if math.isfinite(best) else 0.0):
                best_k, best = k, dlt
        switched = best_k >= 0 and best > theta + tolerance(theta)
        if switched:
            targets[best_k] = Stop.pick(i)
            changed[int(ctx.veh_id[best_k])] = Stop.pick(i)
        steps.append(ThresholdStep(i, int(ctx.veh_id[best_k]) if best_k >= 0 else -1, best, switched, deltas))
    return steps, changed
