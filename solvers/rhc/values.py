"""Step 2b and step 4 of Algorithm 1: travel values ``V``, ``V̄`` (eq. 13-17), rewards and the discount.

The scalar forms (:func:`travel_value`, :func:`total_travel_value`, :func:`simulated_vbar`) are the
reference; :func:`pick_bonus`, :func:`drop_bonus` and :func:`point_values` tabulate the same values
for every vehicle, target and horizon point at once. :func:`immediate_reward` is ``r_{j,g}`` (step 4).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rsopt.core.model import Stop, StopKind
from rsopt.core.network import Point
from rsopt.solvers.rhc.context import DROP, PICK, Context, Ends, Target, dist_matrix, dist_pairs, sub_ends


def discount(delta: float, length: float) -> float:
    """``λ(Δ) = exp(−Δ/Λ)`` (A29); ``Λ = inf`` gives ``λ ≡ 1``."""
    return 1.0 if math.isinf(length) else math.exp(-delta / length)


# ============================================================================ step 2b: travel values (eq. 13-17)
def _prefix_value(ctx: Context, nb: np.ndarray, d_rows: np.ndarray, t: float) -> np.ndarray:
    """``max`` of ``V_pick l(c, t)`` over the first ``n`` neighbours ``l`` of each row, for every ``n``."""
    if nb.shape[1] == 0:
        return np.zeros(nb.shape)
    v = ctx.age_w(t)[nb] + ctx.prox(np.take_along_axis(d_rows, nb, axis=1))
    return np.maximum.accumulate(v, axis=1)


def pick_bonus(ctx: Context, t: float) -> np.ndarray:
    """``max(V^R, V^R̂)`` of every (vehicle, pickup) at time ``t`` with the current loads, shape (A, W).

    ``R``: the ``C_j − N_j − 1`` waiting pickups nearest to ``o_i`` (others than ``i``);
    ``R̂``: the vehicle's known onboard destinations (A15-A16).
    """
    a, w = ctx.n_vehicles, ctx.n_waiting
    if a == 0 or w == 0:
        return np.zeros((a, w))
    pref = _prefix_value(ctx, ctx.nb_w, ctx.d_ww, t)  # (W, K)
    n = ctx.cap - ctx.load - 1  # (A,)
    if pref.shape[1]:
        idx = np.clip(n, 0, pref.shape[1])
        vr = np.where(idx[:, None] > 0, pref[:, np.maximum(idx - 1, 0)].T, 0.0)
    else:
        vr = np.zeros((a, w))
    vh = np.zeros((a, w))
    has = np.flatnonzero(ctx.load > 0)
    if len(has):
        vd = ctx.age_o(t)[None, :] + ctx.prox(ctx.d_wo)  # (W, O): V_drop l at o_i
        vh[has] = np.maximum.reduceat(vd, ctx.onb_start[has], axis=1).T
    return np.maximum(vr, vh)


def drop_bonus(ctx: Context, t: float) -> np.ndarray:
    """``max(V^R, V^R̂)`` of every onboard passenger's drop-off at time ``t``, shape (O,).

    ``R``: the ``C_j − N_j + 1`` waiting pickups nearest to ``r_i``; ``R̂``: the vehicle's other
    onboard destinations.
    """
    o = len(ctx.onb_id)
    if o == 0:
        return np.zeros(0)
    k = ctx.onb_veh
    pref = _prefix_value(ctx, ctx.nb_o, ctx.d_ow, t)  # (O, K)
    n = ctx.cap[k] - ctx.load[k] + 1
    if pref.shape[1]:
        idx = np.clip(n, 0, pref.shape[1])
        vr = np.where(idx > 0, pref[np.arange(o), np.maximum(idx - 1, 0)], 0.0)
    else:
        vr = np.zeros(o)
    cmax = ctx.d_oo.shape[1]
    local = np.arange(cmax)[None, :]
    cols = np.minimum(ctx.onb_start[k][:, None] + local, o - 1)
    own = np.arange(o) - ctx.onb_start[k]
    valid = (local < ctx.load[k][:, None]) & (local != own[:, None])
    vv = np.where(valid, ctx.age_o(t)[cols] + ctx.prox(ctx.d_oo), -np.inf)
    vh = np.maximum(vv.max(axis=1, initial=-np.inf), 0.0) if cmax else np.zeros(o)
    return np.maximum(vr, vh)


def travel_value(ctx: Context, k: int, stop: Stop, x: Point, t: float) -> float:
    """``V_{g,j}(x, t)`` (eq. 13-15) of target ``stop`` for vehicle index ``k``; 0 for another's drop."""
    if stop.kind is StopKind.DROP:
        row = ctx.onb_row.get(int(stop.passenger), -1)
        if row < 0 or int(ctx.onb_veh[row]) != k:
            return 0.0
        c = ctx.onb_dest[row]
        return float(ctx.age_o(t)[row] + ctx.prox(ctx.net.distance(x, c)))
    row = ctx.wait_row[int(stop.passenger)]
    return float(ctx.age_w(t)[row] + ctx.prox(ctx.net.distance(x, ctx.wait_origin[row])))


def _bonus_sim(
    ctx: Context, k: int, h: Target, t: float, load: int, ob: Sequence[int], removed: set[int]
) -> float:
    """``max(V^R, V^R̂)`` of target ``h`` at time ``t`` in a simulated state (load, known onboard, pool)."""
    kind, row = h
    cap = int(ctx.cap[k])
    if kind == PICK:
        n, nb, drow = cap - load - 1, ctx.nb_w[row], ctx.d_ww[row]
    else:
        n, nb, drow = cap - load + 1, ctx.nb_o[row], ctx.d_ow[row]
    best = 0.0
    c_w = (1.0 - ctx.mu) / ctx.w_max
    taken = 0
    for cand in nb:
        if taken >= n:
            break
        m = int(cand)
        if m in removed:
            continue
        taken += 1
        v = c_w * (t - float(ctx.phi[m])) + ctx.mu * max(0.0, ctx.D - float(drow[m])) / ctx.D
        best = max(best, v)
    c_y = (1.0 - ctx.mu) / ctx.y_max
    for o in ob:
        if kind == DROP and o == row:
            continue
        d = ctx.dist_between(h, (DROP, o))
        best = max(best, c_y * (t - float(ctx.rho[o])) + ctx.mu * max(0.0, ctx.D - d) / ctx.D)
    return best


def simulated_vbar(
    ctx: Context, k: int, h: Target, d_to: float, t: float, load: int, ob: Sequence[int], removed: set[int]
) -> float:
    """``V̄`` of target ``h`` for vehicle index ``k``, ``d_to`` meters away at time ``t``, in a simulated state.

    The state is the vehicle's ``load``, its onboard rows ``ob`` and the waiting rows ``removed``
    from the pool; :func:`~rsopt.solvers.rhc.routes.future_route` scores its next stop with it.
    """
    kind, row = h
    age = (
        (1.0 - ctx.mu) * (t - float(ctx.phi[row])) / ctx.w_max
        if kind == PICK
        else (1.0 - ctx.mu) * (t - float(ctx.rho[row])) / ctx.y_max
    )
    return age + ctx.mu * max(0.0, ctx.D - d_to) / ctx.D + _bonus_sim(ctx, k, h, t, load, ob, removed)


def total_travel_value(
    ctx: Context,
    k: int,
    stop: Stop,
    x: Point,
    t: float,
    *,
    load: int | None = None,
    onboard: Sequence[int] | None = None,
    picked: Sequence[int] = (),
) -> float:
    """``V̄_{g,j}(x, t) = V + max(V^R, V^R̂)`` (eq. 17), the reference (scalar) form.

    ``load`` and ``onboard`` (passenger ids with known destinations) default to the vehicle's
    current ones; ``picked`` are waiting passengers taken out of the pool (a simulated future).
    A drop-off of a passenger not on board vehicle ``k`` has value 0 (eq. 15).
    """
    if stop.kind is StopKind.DROP:
        row = ctx.onb_row.get(int(stop.passenger), -1)
        if row < 0 or int(ctx.onb_veh[row]) != k:
            return 0.0
    h = ctx.target_of(k, stop)
    ob = list(ctx.onboard_rows(k)) if onboard is None else [ctx.onb_row[int(i)] for i in onboard]
    n_load = int(ctx.load[k]) if load is None else int(load)
    removed = {ctx.wait_row[int(i)] for i in picked}
    c = ctx.onb_dest[h[1]] if h[0] == DROP else ctx.wait_origin[h[1]]
    return simulated_vbar(ctx, k, h, ctx.net.distance(x, c), t, n_load, ob, removed)


# ============================================================================ V̄ of many targets and points at once
def own_drop_values(ctx: Context, t: float) -> np.ndarray:
    """``V̄`` of every onboard passenger's drop for its own vehicle at ``(x_j, t)``, shape (O,)."""
    return ctx.age_o(t) + ctx.prox(ctx.d_vo) + drop_bonus(ctx, t)


@dataclass(frozen=True, eq=False)
class PointTerms:
    """What ``V̄`` at the horizon points reads besides the points: bonuses and ages at ``t_k + H_k``."""

    pick_bonus: np.ndarray  # (A, W)
    drop_bonus: np.ndarray  # (O,)
    age_w: np.ndarray  # (W,)
    age_o: np.ndarray  # (O,)


def point_terms(ctx: Context, t: float) -> PointTerms:
    return PointTerms(pick_bonus(ctx, t), drop_bonus(ctx, t), ctx.age_w(t), ctx.age_o(t))


def point_values(ctx: Context, fv: np.ndarray, ef: Ends, at: PointTerms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``V̄`` at points ``ef`` (of vehicle indices ``fv``) of the vehicle's own drops and of every pickup.

    Returns ``vdrop`` (points × Cmax: the vehicle's onboard, padded; -inf where no passenger or
    unreachable), ``vpick`` (points × W; -inf where unreachable from the vehicle) and ``orow``, the
    onboard row of each drop column.
    """
    n, w, cmax = len(fv), ctx.n_waiting, ctx.d_oo.shape[1]
    local = np.arange(cmax)[None, :]
    valid = local < ctx.load[fv][:, None]
    orow = np.where(valid, ctx.onb_start[fv][:, None] + local, 0)
    if cmax:  # then some vehicle carries passengers, so the onboard tables are not empty
        od = sub_ends(ctx.ends_o, orow.ravel())
        fa = sub_ends(ef, np.repeat(np.arange(n), cmax))
        d_fo = dist_pairs(ctx.net, fa, od).reshape(n, cmax)
        reach = valid & np.isfinite(ctx.d_vo[orow])
        vdrop = np.where(reach, at.age_o[orow] + ctx.prox(d_fo) + at.drop_bonus[orow], -np.inf)
    else:
        vdrop = np.zeros((n, 0))
    if w:
        d_fw = dist_matrix(ctx.net, ef, ctx.ends_w)
        vpick = at.age_w[None, :] + ctx.prox(d_fw) + at.pick_bonus[fv]
        vpick = np.where(np.isfinite(ctx.d_vw[fv]), vpick, -np.inf)
    else:
        vpick = np.zeros((n, 0))
    return vdrop, vpick, orow


# ============================================================================ step 4: the immediate reward
def immediate_reward(ctx: Context, k: int, g: Target) -> tuple[float, float]:
    """``(r_{j,g}, τ̂_{j,g})``: the reward of reaching ``g`` at ``τ̂ = t_k + d(x_j, c_g)/v_j``."""
    tau = ctx.t + ctx.dist_from_vehicle(k, g) / float(ctx.speed[k])
    return ctx.reward(g, tau), tau
