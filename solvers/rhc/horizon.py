"""Step 1 and step 2a of Algorithm 1: the planning horizon ``H_k`` and the horizon points ``F_j``.

:func:`planning_horizon` is eq. 11-12 (A6), :func:`horizon_points` the frontier of the
shortest-path ball (A11), :func:`wake_horizon` when the controller wakes after a full solve.
"""

from __future__ import annotations

import math

import numpy as np

from rsopt.core.network import Point, RoadNetwork
from rsopt.core.tolerance import tolerance
from rsopt.solvers.rhc.context import Context

#: Meters: a target closer than this to a vehicle is "at" the vehicle (A6).
ZERO_M = 1e-9


# ============================================================================ step 1: H_k (eq. 11-12)
def planning_horizon(ctx: Context, vehicles: np.ndarray | None = None) -> float:
    """``H_k``: the least travel time from a vehicle to a feasible target at positive distance.

    Pickups count only for vehicles that can pick (the paper's ``d = ∞`` for full vehicles);
    zero-distance and unreachable targets are left out, and none at all gives ``inf`` (A6).
    ``vehicles`` (a boolean mask over vehicle indices) restricts the minimum to those vehicles:
    :func:`wake_horizon` uses it for the vehicles that move.
    """
    use = np.ones(ctx.n_vehicles, dtype=bool) if vehicles is None else np.asarray(vehicles, dtype=bool)
    best = math.inf
    rows = ctx.can_pick & use
    if ctx.n_vehicles and ctx.n_waiting and rows.any():
        d = ctx.d_vw[rows]
        ok = (d > ZERO_M) & np.isfinite(d)
        if ok.any():
            tt = np.where(ok, d, np.inf) / ctx.speed[rows][:, None]
            best = min(best, float(tt.min()))
    if len(ctx.onb_id):
        d = ctx.d_vo
        ok = (d > ZERO_M) & np.isfinite(d) & use[ctx.onb_veh]
        if ok.any():
            best = min(best, float((d[ok] / ctx.speed[ctx.onb_veh[ok]]).min()))
    return best


def wake_horizon(ctx: Context, moving: np.ndarray) -> float:
    """When the controller wakes after a full solve: ``H_k`` over the vehicles that move under it.

    Lemma L1 applied to the decision taken: a vehicle left IDLE stands still, so it cannot reach
    any target, and its distances change nothing until some event happens. Counting it, as
    ``t_k + H_k`` does, lets a vehicle idling millimetres from a target wake the controller every
    ``H_k`` (1e-4 s to 1e-7 s was seen) to the same decision while simulated time barely advances:
    the livelock of docs/formulation.md. This equals ``H_k`` whenever a vehicle attaining ``H_k``
    moves; ``inf`` (no wake-up, the next event opens the next epoch) when nobody moves.

    Parameters
    ----------
    moving
        Boolean mask over vehicle indices: the vehicles whose control after the solve is a target.
    """
    return planning_horizon(ctx, vehicles=moving)


# ============================================================================ step 2a: F_j (A11)
def out_degrees(net: RoadNetwork) -> np.ndarray:
    """Number of edges leaving every junction (0 marks a dead end)."""
    return np.bincount(net.edge_from, minlength=net.n_nodes)


def horizon_points(
    net: RoadNetwork, x: Point, radius: float, *, out_degree: np.ndarray | None = None
) -> tuple[Point, ...]:
    """The horizon points ``F_j`` at distance ``radius`` from ``x`` (A11).

    The frontier of the shortest-path ball: junctions at distance exactly ``radius``, the interior
    point of every edge the frontier crosses, and the dead ends inside the ball. An interior point
    of ``x``'s own edge ahead of ``x`` is nearer than the way round suggests, so it is left out (it
    lies inside the ball, not on its frontier). An empty frontier gives ``(x,)``.

    Returns
    -------
    The points, junctions first (ascending), then edge points by ``(edge, offset)``.
    """
    if not (radius > 0 and math.isfinite(radius)):
        return (x,)
    tol = tolerance(radius)
    if x.edge >= 0:
        rest = float(net.edge_length[x.edge]) - x.offset
        if radius < rest - tol:
            return (net.edge_point(x.edge, x.offset + radius),)
    dist = net.distances_from(x)
    found: set[Point] = set()
    for n in np.flatnonzero(np.abs(dist - radius) <= tol):
        found.add(Point(int(n), -1, 0.0))
    da = dist[net.edge_from]
    crossing = (da < radius - tol) & (radius + tol < da + net.edge_length)
    for e in np.flatnonzero(crossing):
        off = radius - float(da[e])
        if int(e) == x.edge and off >= x.offset:
            continue
        found.add(net.edge_point(int(e), off))
    deg = out_degrees(net) if out_degree is None else out_degree
    for n in np.flatnonzero((deg == 0) & (dist < radius - tol)):
        found.add(Point(int(n), -1, 0.0))
    if not found:
        return (x,)
    return tuple(sorted(found, key=lambda p: (p.edge >= 0, p.node if p.edge < 0 else p.edge, p.offset)))
