"""The reference build of the per-event subproblem: Algorithm 1, steps 1-4, one vehicle and one target at a time.

It spells out the steps of :mod:`rsopt.solvers.rhc.horizon`, :mod:`~rsopt.solvers.rhc.active`,
:mod:`~rsopt.solvers.rhc.routes` and :mod:`~rsopt.solvers.rhc.values` in their scalar form;
:mod:`rsopt.solvers.rhc.fast` computes the same subproblem, bit for bit, from arrays, and
:func:`rsopt.solvers.rhc.build.build_subproblem` chooses between them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from rsopt.core.model import Stop
from rsopt.solvers.rhc.active import active_targets
from rsopt.solvers.rhc.context import DROP, PICK, Context, Target
from rsopt.solvers.rhc.horizon import planning_horizon
from rsopt.solvers.rhc.info import BuildInfo
from rsopt.solvers.rhc.params import RHCParams
from rsopt.solvers.rhc.routes import RouteStep, future_route, future_sets, held_pickup_charges, priority_ranks
from rsopt.solvers.rhc.values import discount, immediate_reward
from rsopt.solvers.subproblem import Subproblem


def build_reference(ctx: Context, params: RHCParams) -> tuple[Subproblem, BuildInfo]:
    """Algorithm 1, steps 1-4, on a context: the subproblem of the full solve at ``ctx.t``.

    Returns
    -------
    The :class:`~rsopt.solvers.subproblem.Subproblem` (pairs in canonical order) and a :class:`BuildInfo`
    with ``H_k``, the sets ``Φ_j``, ``F_j``, ``S_j``, ``T_{k,j}`` and every pair's simulated future
    route, all listed by vehicle id up front.
    """
    H = planning_horizon(ctx)
    act = active_targets(ctx, H, sticky=params.sticky_target, own_drop=params.loaded_never_idle)
    ranks, _ = priority_ranks(ctx, params.b, params.gamma)
    fut = future_sets(ctx, ranks)
    if params.exclusive_future:
        holder, charge = held_pickup_charges(ctx, fut)
    pv, pk, pp, rr, ff, tt = [], [], [], [], [], []
    routes: dict[tuple[int, Stop], tuple[RouteStep, ...]] = {}
    taus: dict[tuple[int, Stop], float] = {}
    for k in range(ctx.n_vehicles):
        j = int(ctx.veh_id[k])
        for g in act.active[k]:
            r, tau = immediate_reward(ctx, k, g)
            f, steps = future_route(ctx, k, g, fut[k])
            if params.exclusive_future and g[0] == PICK and int(holder[g[1]]) not in (-1, k):
                f -= float(charge[g[1]])
            if g[0] == PICK and ctx.ride_cost[k] > 0:  # its own ride (A31, ride_charge)
                f -= discount(tau - ctx.t, ctx.lam_length) * float(ctx.ride_cost[k])
            pv.append(k)
            pk.append(g[0])
            pp.append(ctx.key(g)[1])
            rr.append(r)
            ff.append(f)
            tt.append(tau)
            stop = ctx.stop(g)
            routes[(j, stop)] = steps
            taus[(j, stop)] = tau
    sp = Subproblem(
        vehicles=ctx.veh_id, pair_vehicle=np.array(pv, dtype=np.int64), pair_kind=np.array(pk, dtype=np.int64),
        pair_passenger=np.array(pp, dtype=np.int64), r=np.array(rr, dtype=np.float64),
        F=np.array(ff, dtype=np.float64), tau=np.array(tt, dtype=np.float64), reward_mode=params.mode,
        idle=_idle_options(ctx, act.active, params.loaded_never_idle),
    )
    info = BuildInfo(ctx.t, H, ctx, act, fut, ranks, routes, taus)
    # The straightforward build lists every set by vehicle id up front.
    info.horizon_points, info.raw_active, info.active, info.future, info.ranks  # noqa: B018
    return sp, info


def _idle_options(ctx: Context, active: Mapping[int, Sequence[Target]], loaded_never_idle: bool) -> np.ndarray:
    """Whether each vehicle has IDLE: all do, except, with ``loaded_never_idle``, a loaded vehicle with
    a drop in ``S_j`` (a private option, so the subproblem stays feasible)."""
    idle = np.ones(ctx.n_vehicles, dtype=bool)
    if loaded_never_idle:
        for k in range(ctx.n_vehicles):
            if ctx.load[k] > 0 and any(g[0] == DROP for g in active.get(k, ())):
                idle[k] = False
    return idle
