"""Step 3 of Algorithm 1: the future reward ``F_{j,g}`` (eq. 19-27, A19-A31).

Relative responsibility and priority ranks (:func:`priority_ranks`), the capacity cascade into one
future set ``T_{k,j}`` per vehicle (:func:`future_owner`, :func:`future_sets`), the ordered future
route of a pair and its discounted reward (:func:`future_route`), and the charge of a pickup another
vehicle holds (:func:`held_pickup_charges`, A21's ``exclusive_future`` reading).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from rsopt.core.model import Stop
from rsopt.core.tolerance import tolerance
from rsopt.solvers.rhc.context import DEADLINE_TOL_S, DROP, PICK, Context, Target
from rsopt.solvers.rhc.values import discount, simulated_vbar


def responsibility(dbar: np.ndarray | float, gamma: float) -> np.ndarray:
    """The relative responsibility ``p(d̄)`` (eq. 22): 1 up to ``Γ``, linear to 0 at ``1 − Γ``.

    As printed (A26): continuous, non-increasing, ``p(Γ) = 1`` and ``p(1 − Γ) = 0``.
    """
    d = np.asarray(dbar, dtype=np.float64)
    # Piecewise as printed, so that the end points are exact (the linear piece alone rounds there).
    mid = np.clip((1.0 - gamma - d) / (1.0 - 2.0 * gamma), 0.0, 1.0)
    return np.where(d <= gamma, 1.0, np.where(d >= 1.0 - gamma, 0.0, mid))


def priority_ranks(ctx: Context, b: int, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Priority ranks of the vehicles for every waiting passenger (eq. 19-24, A22).

    Returns
    -------
    ranks
        Shape ``(W, b + 1)``: vehicle index of rank 1, 2, ... per waiting row, -1 past the last rank.
    p
        Shape ``(W, b + 1)``: the responsibility ``p`` of the vehicle in the same cell (0 past B_l).

    ``B_l`` is the ``b`` nearest vehicles reachable from ``o_l`` (ties by id). Since ``p`` falls with
    the distance inside ``B_l`` and is 0 outside, the vehicles with ``p > 0`` are a prefix of the
    (distance, id) order and get ranks in that order; when exactly one reachable vehicle is left
    after them, it gets the next rank (the vacuous case of the strict inequality).
    """
    a, w = ctx.n_vehicles, ctx.n_waiting
    width = b + 1
    ranks = np.full((w, width), -1, dtype=np.int64)
    pval = np.zeros((w, width))
    if a == 0 or w == 0:
        return ranks, pval
    order = np.argsort(ctx.d_vw, axis=0, kind="stable")[:width]  # (<=b+1, W), ties by vehicle id
    dtop = np.take_along_axis(ctx.d_vw, order, axis=0)
    n_reach = np.isfinite(ctx.d_vw).sum(axis=0)
    bsize = np.minimum(b, n_reach)
    pos = np.arange(order.shape[0])[:, None]
    in_b = pos < bsize[None, :]
    total = np.where(in_b, dtop, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        dbar = np.where(total > 0, dtop / np.where(total > 0, total, 1.0), 1.0 / np.maximum(bsize, 1))
    dbar = np.where(in_b, dbar, 1.0)
    p = np.where(in_b, responsibility(dbar, gamma), 0.0)
    n_pos = (p > 0).sum(axis=0)
    ranked = pos < n_pos[None, :]
    lone = (pos == n_pos[None, :]) & ((n_reach - n_pos) == 1)[None, :]
    use = ranked | lone
    ranks[:, : order.shape[0]] = np.where(use, order, -1).T
    pval[:, : order.shape[0]] = np.where(use, p, 0.0).T
    return ranks, pval


def future_owner(ctx: Context, ranks: np.ndarray) -> np.ndarray:
    """The vehicle index whose ``T_{k,j}`` takes every waiting row (-1: none), by the capacity cascade (A23).

    Each vehicle starts with ``quota = C_j − N_j`` (0 if leaving); for rank m = 1, 2, ... it takes
    its still-unassigned rank-m passengers in order of ``(d(x_j, o_l), l)`` while its quota lasts;
    what it does not take passes to the passenger's rank m+1 vehicle.
    """
    a, w = ctx.n_vehicles, ctx.n_waiting
    quota = np.where(ctx.can_pick, ctx.cap - ctx.load, 0).astype(np.int64)
    owner = np.full(w, -1, dtype=np.int64)
    for m in range(ranks.shape[1]):
        cand = np.flatnonzero((owner < 0) & (ranks[:, m] >= 0))
        if len(cand) == 0:
            continue
        j = ranks[cand, m]
        d = ctx.d_vw[j, cand]
        srt = np.lexsort((cand, d, j))  # waiting rows ascend with id
        cand, j = cand[srt], j[srt]
        first = np.searchsorted(j, j, side="left")
        take = (np.arange(len(j)) - first) < quota[j]
        owner[cand[take]] = j[take]
        quota -= np.bincount(j[take], minlength=a)
    return owner


def future_sets(ctx: Context, ranks: np.ndarray) -> dict[int, tuple[Target, ...]]:
    """``T_{k,j}`` per vehicle index: its own drops plus the pickups :func:`future_owner` gives it."""
    owner = future_owner(ctx, ranks)
    out: dict[int, tuple[Target, ...]] = {}
    for k in range(ctx.n_vehicles):
        drops = [(DROP, o) for o in ctx.onboard_rows(k)]
        picks = [(PICK, int(r)) for r in np.flatnonzero(owner == k)]
        out[k] = tuple(drops + picks)
    return out


@dataclass(frozen=True)
class RouteStep:
    """One simulated future stop: the target, its predicted time, the load after it, its reward."""

    stop: Stop
    tau: float
    load: int
    reward: float
    discount: float


def future_route(ctx: Context, k: int, g: Target, future: Sequence[Target]) -> tuple[float, tuple[RouteStep, ...]]:
    """The ordered future route of pair ``(j, g)`` and its discounted reward ``F_{j,g}`` (eq. 25-27).

    From ``c_g`` at ``τ̂_{j,g}``, repeatedly go to the eligible target of ``T_{k,j} \\ {g}`` with the
    largest ``V̄`` at the current point and time (drops always, pickups while a seat is free; ties by
    canonical key), with ``V̄`` evaluated in the simulated state: load, known onboard destinations
    and the pool of waiting passengers. A picked passenger keeps its seat to the end (A31); with
    ``ride_charge`` each future pickup's reward is net of its estimated ride (``ctx.ride_cost``).
    With deadlines (``ctx.deadlines``) a pickup the route would reach after its pickup deadline is not
    eligible: a passenger who cannot be reached in time contributes nothing to ``F``.
    """
    tau = ctx.t + ctx.dist_from_vehicle(k, g) / float(ctx.speed[k])
    kind, row = g
    cap = int(ctx.cap[k])
    load = int(ctx.load[k]) + (1 if kind == PICK else -1)
    ob = [o for o in ctx.onboard_rows(k) if not (kind == DROP and o == row)]
    removed = {row} if kind == PICK else set()
    rem = [h for h in future if h != g]
    pos = g
    total = 0.0
    steps: list[RouteStep] = []
    v = float(ctx.speed[k])
    while True:
        eligible = [h for h in rem if h[0] == DROP or load < cap]
        if ctx.deadlines:
            eligible = [h for h in eligible if h[0] == DROP or tau + ctx.dist_between(pos, h) / v
                        <= float(ctx.pick_deadline[h[1]]) + DEADLINE_TOL_S]
        if not eligible:
            break
        vals = [simulated_vbar(ctx, k, h, ctx.dist_between(pos, h), tau, load, ob, removed) for h in eligible]
        best = max(vals)
        tol = tolerance(best)
        theta = min((h for h, val in zip(eligible, vals, strict=True) if val >= best - tol), key=ctx.key)
        tau = tau + ctx.dist_between(pos, theta) / v
        lam = discount(tau - ctx.t, ctx.lam_length)
        rew = ctx.reward(theta, tau)
        if theta[0] == PICK:
            rew -= float(ctx.ride_cost[k])  # the picked passenger's own ride (A31, ride_charge)
        total += lam * rew
        pos = theta
        rem.remove(theta)
        if theta[0] == PICK:
            load += 1
            removed.add(theta[1])
        else:
            load -= 1
            ob.remove(theta[1])
        steps.append(RouteStep(ctx.stop(theta), tau, load, rew, lam))
    return total, tuple(steps)


def held_pickup_charges(ctx: Context, future: Mapping[int, Sequence[Target]]) -> tuple[np.ndarray, np.ndarray]:
    """The holder of every waiting row in the future sets, and what the pickup earns that holder.

    For the ``exclusive_future`` reading of A21: a passenger in ``T_{k,q}`` is counted in every
    future reward ``F_{q,·}``, so another vehicle ``j`` that takes it as its first target is charged
    ``λ(τ_q − t_k)·rew(pick l, τ_q)`` with ``τ_q = t_k + τ_q(x_q, o_l)`` (the holder's direct
    arrival). The pair then nets ``rew(l, τ̂_{j,l}) − that charge``, about ``μ_w(τ_q − τ̂_{j,l})``:
    the time it saves, not a second count of ``μ_w T``.

    Returns
    -------
    holder
        Shape ``(W,)``: vehicle index whose ``T_{k,q}`` holds the waiting row, -1 for none.
    charge
        Shape ``(W,)``: the charge (0 where ``holder`` is -1).
    """
    w = ctx.n_waiting
    holder = np.full(w, -1, dtype=np.int64)
    charge = np.zeros(w)
    for q, targets in future.items():
        for kind, row in targets:
            if kind == PICK:
                holder[row] = q
    for w_row in np.flatnonzero(holder >= 0):
        row, h = int(w_row), int(holder[w_row])
        tau = ctx.t + float(ctx.d_vw[h, row]) / float(ctx.speed[h])
        charge[row] = discount(tau - ctx.t, ctx.lam_length) * ctx.reward((PICK, row), tau)
    return holder, charge
