"""Step 2c of Algorithm 1: the active target sets ``S_j`` (eq. 18, A6, A12), one vehicle at a time.

This is the reference form; :func:`rsopt.solvers.rhc.fast.active_pairs` computes the same sets for all
vehicles at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rsopt.core.model import Stop, StopKind
from rsopt.core.network import Point
from rsopt.core.tolerance import tolerance, tolerances
from rsopt.solvers.rhc.context import DROP, PICK, Context, Target, point_ends
from rsopt.solvers.rhc.horizon import ZERO_M, horizon_points, out_degrees
from rsopt.solvers.rhc.values import own_drop_values, point_terms, point_values

ROW_CHUNK = 2_000_000  # matrix cells per chunk when scoring horizon points (bounds memory at 1,000 vehicles)


# ============================================================================ step 2c: S_j (eq. 18)
@dataclass(frozen=True)
class ActiveSets:
    """Per vehicle index: the horizon points, the raw argmax set and the active set ``S_j``."""

    points: dict[int, tuple[Point, ...]]
    raw: dict[int, tuple[Target, ...]]
    active: dict[int, tuple[Target, ...]]


def active_targets(ctx: Context, H: float, *, sticky: bool = False, own_drop: bool = False) -> ActiveSets:
    """The active target sets ``S_j`` (eq. 18, A6, A12).

    At every horizon point ``x`` of ``F_j`` and time ``t_k + H_k``, the targets of largest ``V̄``
    (every waiting pickup and the vehicle's own drops; ties within ε all kept) are collected; the
    union is intersected with ``Φ_j``, with the argmax over ``Φ_j`` as fallback when that is empty.
    Zero-distance feasible targets join ``S_j`` directly. Targets unreachable from the vehicle are
    never candidates (their arrival time would be infinite). With ``sticky`` the current target joins
    when feasible (A12); with ``own_drop`` a loaded vehicle whose ``S_j`` has no drop gets its drop of
    largest ``V̄`` at ``(x_j, t_k + H_k)`` (``t_k`` when ``H_k = ∞``), ties by id (``loaded_never_idle``).
    """
    a = ctx.n_vehicles
    points: dict[int, tuple[Point, ...]] = {}
    raw: dict[int, tuple[Target, ...]] = {}
    active: dict[int, tuple[Target, ...]] = {}
    need = [k for k in range(a) if ctx.load[k] > 0 or (ctx.can_pick[k] and ctx.n_waiting)]
    if math.isfinite(H) and need:
        deg = out_degrees(ctx.net)
        for k in need:
            points[k] = horizon_points(ctx.net, ctx.veh_pos[k], float(ctx.speed[k]) * H, out_degree=deg)
        _score_points(ctx, H, need, points, raw, active)
    zero: dict[int, set[Target]] = {}
    for k, w in zip(*np.nonzero((ctx.d_vw <= ZERO_M) & ctx.can_pick[:, None]), strict=True):
        zero.setdefault(int(k), set()).add((PICK, int(w)))
    for o in np.flatnonzero(ctx.d_vo <= ZERO_M):
        zero.setdefault(int(ctx.onb_veh[o]), set()).add((DROP, int(o)))
    for k in range(a):
        s = set(active.get(k, ())) | zero.get(k, set())
        u = ctx.veh_target[k]
        if sticky and u is not None:
            g = _feasible_target(ctx, k, u)
            if g is not None and math.isfinite(ctx.dist_from_vehicle(k, g)):
                s.add(g)
        if own_drop and ctx.load[k] > 0 and not any(g[0] == DROP for g in s):
            g = _best_own_drop(ctx, k, ctx.t + H if math.isfinite(H) else ctx.t)
            if g is not None:
                s.add(g)
        active[k] = tuple(sorted(s, key=ctx.key))
    return ActiveSets(points, raw, active)


def _best_own_drop(ctx: Context, k: int, t: float) -> Target | None:
    """The reachable drop of vehicle index ``k`` of largest ``V̄`` at ``(x_j, t)``; ties: lowest id."""
    rows = np.array(ctx.onboard_rows(k), dtype=np.int64)
    rows = rows[np.isfinite(ctx.d_vo[rows])]
    if len(rows) == 0:
        return None
    v = own_drop_values(ctx, t)[rows]
    best = float(v.max())
    return (DROP, int(rows[np.flatnonzero(v >= best - tolerance(best))[0]]))


def _feasible_target(ctx: Context, k: int, stop: Stop) -> Target | None:
    """``stop`` as a target of ``Φ_j`` for vehicle index ``k``, or None when it is not in ``Φ_j``."""
    if stop.kind is StopKind.PICK:
        row = ctx.wait_row.get(int(stop.passenger), -1)
        return (PICK, row) if row >= 0 and ctx.can_pick[k] else None
    row = ctx.onb_row.get(int(stop.passenger), -1)
    return (DROP, row) if row >= 0 and int(ctx.onb_veh[row]) == k else None


def _score_points(
    ctx: Context,
    H: float,
    need: list[int],
    points: dict[int, tuple[Point, ...]],
    raw: dict[int, tuple[Target, ...]],
    active: dict[int, tuple[Target, ...]],
) -> None:
    """Evaluate ``V̄`` at every horizon point, vectorized over points and targets, in row chunks."""
    tH = ctx.t + H
    w = ctx.n_waiting
    cmax = ctx.d_oo.shape[1]
    at = point_terms(ctx, tH)
    per_row = max(1, w + cmax)
    chunk: list[int] = []
    rows = 0
    groups: list[list[int]] = []
    for k in need:
        if chunk and (rows + len(points[k])) * per_row > ROW_CHUNK:
            groups.append(chunk)
            chunk, rows = [], 0
        chunk.append(k)
        rows += len(points[k])
    if chunk:
        groups.append(chunk)
    raw_sets: dict[int, set[Target]] = {}
    fb_sets: dict[int, set[Target]] = {}
    for grp in groups:
        fv = np.concatenate([np.full(len(points[k]), k) for k in grp]).astype(np.int64)
        vdrop, vpick, orow = point_values(ctx, fv, point_ends(ctx.net, [p for k in grp for p in points[k]]), at)
        m = np.concatenate([vdrop, vpick], axis=1)
        _collect_ties(m, fv, cmax, orow, raw_sets)
        # Fallback (A12) for vehicles that cannot pick: their Φ holds only drops.
        nopick = ~ctx.can_pick[fv]
        if nopick.any() and cmax:
            _collect_ties(np.where(nopick[:, None], vdrop, -np.inf), fv, cmax, orow, fb_sets)
    for k in need:
        got = raw_sets.get(k, set())
        raw[k] = tuple(sorted(got, key=ctx.key))
        feas = {g for g in got if g[0] == DROP or ctx.can_pick[k]}
        if not feas:  # Φ_j is not empty here (k is in need), so the fallback has candidates
            feas = fb_sets.get(k, set())
        active[k] = tuple(sorted(feas, key=ctx.key))


def _collect_ties(m: np.ndarray, fv: np.ndarray, cmax: int, orow: np.ndarray, out: dict[int, set[Target]]) -> None:
    if m.shape[1] == 0:
        return
    best = m.max(axis=1)
    ok = np.isfinite(best)
    tol = tolerances(np.where(ok, best, 0.0))
    hit = (m >= (best - tol)[:, None]) & ok[:, None]
    for r, c in zip(*np.nonzero(hit), strict=True):
        k = int(fv[r])
        g: Target = (DROP, int(orow[r, c])) if c < cmax else (PICK, int(c - cmax))
        out.setdefault(k, set()).add(g)
