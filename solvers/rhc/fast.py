"""The fast path of the RHC build: the subproblem of :func:`rsopt.solvers.rhc.reference.build_reference`, from arrays.

:mod:`rsopt.solvers.rhc.reference` spells Algorithm 1 out step by step, one vehicle and one target at a time;
it is the reference. This module computes the same subproblem, bit for bit, with the per-vehicle and
per-pair Python loops replaced by array operations over all vehicles, points and pairs at once:

- the horizon points of a vehicle whose ball ends on its own edge (most of them, since ``H_k`` is
  the least travel time to any target) are computed for all such vehicles together; the others go
  through :func:`~rsopt.solvers.rhc.horizon.horizon_points`;
- the active target sets are integer codes ``(vehicle, kind, row)``; their union, order and the
  fallback are sorts and masks, not Python sets of tuples;
- ``r``, ``τ̂``, the held-pickup charges and the idle options are computed for every pair at once,
  with the same floating-point operations in the same order as the scalar reference;
- a pair whose future set holds nothing besides its own target has ``F = 0`` without a walk; only
  the others walk :func:`~rsopt.solvers.rhc.routes.future_route`;
- what only logs and tests read (the sets by vehicle id, the routes, the points as
  :class:`~rsopt.core.network.Point`) is assembled on first access.

``tests/solvers/test_scale_equivalence.py`` checks the two builds equal on random states and whole runs.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable

import numpy as np

from rsopt.core.model import Stop
from rsopt.core.network import Point
from rsopt.core.tolerance import tolerances
from rsopt.solvers.rhc.active import ROW_CHUNK
from rsopt.solvers.rhc.context import DEADLINE_TOL_S, DROP, PICK, Context, Target, ends_of
from rsopt.solvers.rhc.horizon import ZERO_M, out_degrees, planning_horizon
from rsopt.solvers.rhc.info import BuildInfo
from rsopt.solvers.rhc.params import RHCParams
from rsopt.solvers.rhc.routes import RouteStep, future_owner, priority_ranks
from rsopt.solvers.rhc.values import own_drop_values, point_terms, point_values
from rsopt.solvers.subproblem import Subproblem

_SNAP = 1e-9  # meters: rsopt.core.network's snap of an offset to the junction at an edge end


class ActivePairs:
    """The active target sets of all vehicles as sorted arrays (vehicle index, kind, row).

    Pairs are in the canonical order: by vehicle index, drops before picks, rows ascending (rows
    ascend with passenger id within a vehicle's drops and among the waiting). ``points`` and ``raw``
    are kept as arrays too and listed per vehicle on first access, as
    :class:`~rsopt.solvers.rhc.active.ActiveSets` lists them.
    """

    def __init__(self, ctx: Context, vehicle: np.ndarray, kind: np.ndarray, row: np.ndarray,
                 raw: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                 pts: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> None:
        self.vehicle, self.kind, self.row = vehicle, kind, row
        self._ctx = ctx
        self._raw = raw  # the vehicles scored, then the raw argmax pairs (vehicle, kind, row)
        self._pts = pts  # owner vehicle index, node, edge, offset

    @functools.cached_property
    def points(self) -> dict[int, tuple[Point, ...]]:
        owner, node, edge, off = self._pts
        out: dict[int, list[Point]] = {}
        for k, n, e, o in zip(owner.tolist(), node.tolist(), edge.tolist(), off.tolist(), strict=True):
            out.setdefault(k, []).append(Point(n, e, o))
        return {k: tuple(v) for k, v in out.items()}

    @functools.cached_property
    def raw(self) -> dict[int, tuple[Target, ...]]:
        need, rv, rk, rr = self._raw
        return _group(need.tolist(), rv, rk, rr)

    @functools.cached_property
    def active(self) -> dict[int, tuple[Target, ...]]:
        return _group(range(self._ctx.n_vehicles), self.vehicle, self.kind, self.row)


def _group(keys: Iterable[int], vehicle: np.ndarray, kind: np.ndarray, row: np.ndarray,
           ) -> dict[int, tuple[Target, ...]]:
    out: dict[int, list[Target]] = {int(k): [] for k in keys}
    for k, g, r in zip(vehicle.tolist(), kind.tolist(), row.tolist(), strict=True):
        out[k].append((g, r))
    return {k: tuple(v) for k, v in out.items()}


# ============================================================================ pair codes
class PairCodes:
    """``(vehicle, kind, row)`` as one integer whose order is the canonical pair order."""

    def __init__(self, ctx: Context) -> None:
        self.m = max(ctx.n_waiting, len(ctx.onb_id), 1)

    def encode(self, vehicle: np.ndarray, kind: np.ndarray, row: np.ndarray) -> np.ndarray:
        return (vehicle.astype(np.int64) * 2 + kind) * self.m + row

    def decode(self, code: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        vk, row = np.divmod(code, self.m)
        vehicle, kind = np.divmod(vk, 2)
        return vehicle, kind, row


# ============================================================================ horizon points
def horizon_point_arrays(ctx: Context, H: float, need: np.ndarray) -> tuple[np.ndarray, ...]:
    """The horizon points of the vehicles ``need`` (ascending indices) as arrays, grouped by vehicle.

    Returns ``(owner, node, edge, offset)``; each vehicle's points in the order of
    :func:`~rsopt.solvers.rhc.horizon.horizon_points`. Vehicles whose ball ends on their own edge get the
    one point ahead at once; a radius that is not positive and finite gives the vehicle's position.
    """
    net = ctx.net
    radius = ctx.speed[need] * H
    edge, off = ctx.ends_v.edge[need], ctx.ends_v.offset[need]
    node = np.where(edge >= 0, -1, ctx.ends_v.exit_node[need])
    with np.errstate(invalid="ignore"):
        trivial = ~((radius > 0) & np.isfinite(radius))
    tol = tolerances(np.where(trivial, 0.0, radius))
    on_edge = edge >= 0
    e = np.where(on_edge, edge, 0)
    length = net.edge_length[e]
    with np.errstate(invalid="ignore"):
        ahead = ~trivial & on_edge & (radius < (length - off) - tol)
    general = ~trivial & ~ahead
    # The point ahead on the own edge: rsopt.core.network.edge_point's snapping to either end.
    a_off = off + np.where(ahead, radius, 0.0)
    a_node = np.where(a_off <= _SNAP, net.edge_from[e], np.where(a_off >= length - _SNAP, net.edge_to[e], -1))
    a_edge = np.where(a_node >= 0, -1, e)
    a_off = np.where(a_node >= 0, 0.0, a_off)
    one = trivial | ahead
    parts_owner = [need[one]]
    parts_node = [np.where(ahead, a_node, node)[one]]
    parts_edge = [np.where(ahead, a_edge, edge)[one]]
    parts_off = [np.where(ahead, a_off, off)[one]]
    if general.any():
        for part, more in zip((parts_owner, parts_node, parts_edge, parts_off),
                              _frontiers(ctx, need[general], radius[general], tol[general]), strict=True):
            part.append(more)
    owner = np.concatenate(parts_owner)
    order = np.argsort(owner, kind="stable")
    return (owner[order], np.concatenate(parts_node)[order], np.concatenate(parts_edge)[order],
            np.concatenate(parts_off)[order])


def _frontiers(ctx: Context, ks: np.ndarray, radius: np.ndarray, tol: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`~rsopt.solvers.rhc.horizon.horizon_points` of the vehicles ``ks`` whose ball leaves their edge, together.

    Junctions at distance ``radius`` (within ``tol``), the point of every edge the frontier crosses
    (snapped as :meth:`~rsopt.core.network.RoadNetwork.edge_point` snaps), dead ends inside the ball;
    duplicates merged, sorted junctions first, then by ``(edge, offset)``; the position itself for
    an empty frontier. Returns ``(owner, node, edge, offset)`` grouped by vehicle.
    """
    net = ctx.net
    ev = ctx.ends_v
    x_edge, x_off = ev.edge[ks], ev.offset[ks]
    dist = ev.pre[ks][:, None] + net.dist[ev.exit_node[ks]]  # d(x_j, n), as RoadNetwork.distances_from
    r, tl = radius[:, None], tol[:, None]
    jv, jn = np.nonzero(np.abs(dist - r) <= tl)
    da = dist[:, net.edge_from]
    length = net.edge_length[None, :]
    cross = (da < r - tl) & (r + tl < da + length)
    cv, ce = np.nonzero(cross)
    c_off = radius[cv] - da[cv, ce]
    keep = ~((ce == x_edge[cv]) & (c_off >= x_off[cv]))  # ahead on the own edge: inside the ball
    cv, ce, c_off = cv[keep], ce[keep], c_off[keep]
    lo_end, hi_end = c_off <= _SNAP, c_off >= net.edge_length[ce] - _SNAP
    c_node = np.where(lo_end, net.edge_from[ce], np.where(hi_end, net.edge_to[ce], -1))
    c_edge = np.where(c_node >= 0, -1, ce)
    c_off = np.where(c_node >= 0, 0.0, c_off)
    dead = out_degrees(net) == 0
    dv, dn = np.nonzero(dead[None, :] & (dist < r - tl))
    v = np.concatenate([jv, cv, dv])
    node = np.concatenate([jn, c_node, dn]).astype(np.int64)
    edge = np.concatenate([np.full(len(jv), -1), c_edge, np.full(len(dv), -1)]).astype(np.int64)
    off = np.concatenate([np.zeros(len(jv)), c_off, np.zeros(len(dv))])
    is_edge = edge >= 0
    order = np.lexsort((off, np.where(is_edge, edge, node), is_edge, v))
    v, node, edge, off = v[order], node[order], edge[order], off[order]
    first = np.ones(len(v), dtype=bool)
    first[1:] = (v[1:] != v[:-1]) | (node[1:] != node[:-1]) | (edge[1:] != edge[:-1]) | (off[1:] != off[:-1])
    v, node, edge, off = v[first], node[first], edge[first], off[first]
    none = np.flatnonzero(np.bincount(v, minlength=len(ks)) == 0)  # an empty frontier: the position itself
    if len(none):
        v = np.concatenate([v, none])
        node = np.concatenate([node, np.where(x_edge[none] >= 0, -1, ev.exit_node[ks][none])])
        edge = np.concatenate([edge, x_edge[none]])
        off = np.concatenate([off, x_off[none]])
        order = np.argsort(v, kind="stable")
        v, node, edge, off = v[order], node[order], edge[order], off[order]
    return ks[v], node, edge, off


# ============================================================================ active target sets
def active_pairs(ctx: Context, H: float, *, sticky: bool, own_drop: bool) -> ActivePairs:
    """:func:`~rsopt.solvers.rhc.active.active_targets`, for all vehicles at once."""
    a, w, o = ctx.n_vehicles, ctx.n_waiting, len(ctx.onb_id)
    codes = PairCodes(ctx)
    empty = np.zeros(0, dtype=np.int64)
    need = np.flatnonzero((ctx.load > 0) | (ctx.can_pick & (w > 0)))
    pts: tuple[np.ndarray, ...] = (empty, empty, empty, np.zeros(0))
    raw_code = feas_code = empty
    if math.isfinite(H) and len(need):
        pts = horizon_point_arrays(ctx, H, need)
        raw_code, fb_code = score_points(ctx, H, pts, codes)
        rv, rk, _ = codes.decode(raw_code)
        keep = (rk == DROP) | ctx.can_pick[rv]
        feas_code = raw_code[keep]
        # Vehicles in need without a feasible argmax take the fallback (the argmax over their drops).
        has = np.zeros(a, dtype=bool)
        has[rv[keep]] = True
        fv, _, _ = codes.decode(fb_code)
        feas_code = np.concatenate([feas_code, fb_code[~has[fv]]])
    parts = [feas_code]
    # Zero-distance feasible targets join directly.
    zk, zw = np.nonzero((ctx.d_vw <= ZERO_M) & ctx.can_pick[:, None])
    parts.append(codes.encode(zk, np.full(len(zk), PICK), zw))
    zo = np.flatnonzero(ctx.d_vo <= ZERO_M)
    parts.append(codes.encode(ctx.onb_veh[zo], np.full(len(zo), DROP), zo))
    if sticky:
        parts.append(_sticky_codes(ctx, codes))
    code = np.unique(np.concatenate(parts))
    if own_drop and o:
        pv, pk, _ = codes.decode(code)
        has_drop = np.zeros(a, dtype=bool)
        has_drop[pv[pk == DROP]] = True
        lacking = np.flatnonzero((ctx.load > 0) & ~has_drop)
        if len(lacking):
            t_own = ctx.t + H if math.isfinite(H) else ctx.t
            rows = _best_own_drops(ctx, lacking, own_drop_values(ctx, t_own))
            got = rows >= 0
            code = np.unique(np.concatenate([code, codes.encode(lacking[got], np.full(int(got.sum()), DROP),
                                                                rows[got])]))
    vehicle, kind, row = codes.decode(code)
    rv, rk, rr = codes.decode(raw_code)
    scored = need if math.isfinite(H) else empty  # the reference lists raw sets only where it scored
    return ActivePairs(ctx, vehicle, kind, row, (scored, rv, rk, rr), pts)  # type: ignore[arg-type]


def _sticky_codes(ctx: Context, codes: PairCodes) -> np.ndarray:
    """The current target of every vehicle, where it is in ``Φ_j`` and reachable (A12)."""
    a = ctx.n_vehicles
    if len(ctx.target_kind) == a:  # make_context's arrays of veh_target
        kind, pid = ctx.target_kind, ctx.target_pid
    else:
        kind = np.fromiter((-1 if u is None else u[0] for u in ctx.veh_target), np.int64, a)
        pid = np.fromiter((-1 if u is None else u[1] for u in ctx.veh_target), np.int64, a)
    row = np.full(a, -1, dtype=np.int64)
    pick = np.flatnonzero((kind == PICK) & ctx.can_pick)
    if len(pick) and ctx.n_waiting:
        w = np.minimum(np.searchsorted(ctx.wait_id, pid[pick]), ctx.n_waiting - 1)
        ok = (ctx.wait_id[w] == pid[pick]) & np.isfinite(ctx.d_vw[pick, w])
        row[pick[ok]] = w[ok]
    drop = np.flatnonzero(kind == DROP)
    if len(drop):
        o = np.array([ctx.onb_row.get(i, -1) for i in pid[drop].tolist()], dtype=np.int64)
        ok = o >= 0
        ok[ok] = (ctx.onb_veh[o[ok]] == drop[ok]) & np.isfinite(ctx.d_vo[o[ok]])
        row[drop[ok]] = o[ok]
    k = np.flatnonzero(row >= 0)
    return codes.encode(k, kind[k], row[k])


def _best_own_drops(ctx: Context, vehicles: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Per vehicle: the onboard row of its reachable drop of largest ``V̄`` (ties: lowest id), -1 for none."""
    cmax = ctx.d_oo.shape[1]
    local = np.arange(cmax)[None, :]
    valid = local < ctx.load[vehicles][:, None]
    rows = np.where(valid, ctx.onb_start[vehicles][:, None] + local, 0)
    valid &= np.isfinite(ctx.d_vo[rows])
    v = np.where(valid, values[rows], -np.inf)
    best = v.max(axis=1)
    ok = valid.any(axis=1)
    tol = tolerances(np.where(ok, best, 0.0))
    first = np.argmax(valid & (v >= (best - tol)[:, None]), axis=1)
    return np.where(ok, rows[np.arange(len(vehicles)), first], -1)


def score_points(ctx: Context, H: float, pts: tuple[np.ndarray, ...], codes: PairCodes,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``V̄`` at every horizon point; the codes of the raw argmax pairs and of the drop-only fallback."""
    owner, node, edge, off = pts
    cmax = ctx.d_oo.shape[1]
    at = point_terms(ctx, ctx.t + H)
    step = max(1, ROW_CHUNK // max(1, ctx.n_waiting + cmax))
    raw: list[np.ndarray] = []
    fb: list[np.ndarray] = []
    for lo in range(0, len(owner), step):
        sl = slice(lo, lo + step)
        fv = owner[sl]
        vdrop, vpick, orow = point_values(ctx, fv, ends_of(ctx.net, node[sl], edge[sl], off[sl]), at)
        raw.append(_ties(np.concatenate([vdrop, vpick], axis=1), fv, cmax, orow, codes))
        nopick = ~ctx.can_pick[fv]
        if nopick.any() and cmax:
            fb.append(_ties(np.where(nopick[:, None], vdrop, -np.inf), fv, cmax, orow, codes))
    empty = np.zeros(0, dtype=np.int64)
    return (np.unique(np.concatenate(raw)) if raw else empty, np.unique(np.concatenate(fb)) if fb else empty)


def _ties(m: np.ndarray, fv: np.ndarray, cmax: int, orow: np.ndarray, codes: PairCodes) -> np.ndarray:
    """Codes of the targets within the tie tolerance of each row's maximum (as ``active`` keeps them)."""
    if m.shape[1] == 0:
        return np.zeros(0, dtype=np.int64)
    best = m.max(axis=1)
    ok = np.isfinite(best)
    tol = tolerances(np.where(ok, best, 0.0))
    r_idx, c_idx = np.nonzero((m >= (best - tol)[:, None]) & ok[:, None])
    is_drop = c_idx < cmax
    row = c_idx - cmax
    if cmax:
        row = np.where(is_drop, orow[r_idx, np.minimum(c_idx, cmax - 1)], row)
    return codes.encode(fv[r_idx], np.where(is_drop, DROP, PICK), row)


# ============================================================================ the subproblem
def _discounts(delta: np.ndarray, length: float) -> np.ndarray:
    """``λ(Δ)`` elementwise, with :func:`math.exp` as the scalar :func:`~rsopt.solvers.rhc.values.discount`."""
    if math.isinf(length):
        return np.ones(len(delta))
    return np.array([math.exp(-d / length) for d in delta.tolist()], dtype=np.float64)


def build_fast(ctx: Context, params: RHCParams) -> tuple[Subproblem, BuildInfo]:
    """:func:`~rsopt.solvers.rhc.reference.build_reference` on a context, vectorized, bit for bit."""
    H = planning_horizon(ctx)
    act = active_pairs(ctx, H, sticky=params.sticky_target, own_drop=params.loaded_never_idle)
    ranks, _ = priority_ranks(ctx, params.b, params.gamma)
    owner = future_owner(ctx, ranks)
    pv, pk, pr = act.vehicle, act.kind, act.row
    is_pick = pk == PICK
    wr = np.where(is_pick, pr, 0)  # a row index valid in the waiting tables (read only where is_pick)
    orw = np.where(is_pick, 0, pr)
    n = len(pv)
    d = np.empty(n)
    if ctx.n_waiting:
        d[is_pick] = ctx.d_vw[pv[is_pick], pr[is_pick]]
    if len(ctx.onb_id):
        d[~is_pick] = ctx.d_vo[pr[~is_pick]]
    tau = ctx.t + d / ctx.speed[pv]
    r = np.empty(n)
    if ctx.n_waiting:
        r[is_pick] = ctx.mu_w * (ctx.T - (tau[is_pick] - ctx.phi_r[wr[is_pick]]))
    if len(ctx.onb_id):
        r[~is_pick] = ctx.mu_y * (ctx.T - (tau[~is_pick] - ctx.rho_r[orw[~is_pick]]))
    # F: only pairs whose future set holds something besides their own target walk a route.
    held = owner >= 0
    n_fut = ctx.load + np.bincount(owner[held], minlength=ctx.n_vehicles)
    in_fut = ~is_pick | (owner[wr] == pv) if ctx.n_waiting else ~is_pick
    walk = np.flatnonzero(n_fut[pv] - in_fut > 0)
    F = np.zeros(n)
    steps_of: dict[int, list[_Step]] = {}
    if len(walk):
        F[walk], steps = walk_routes(ctx, pv[walk], pk[walk], pr[walk], tau[walk],
                                     future_lists(ctx, owner, np.unique(pv[walk])))
        steps_of = dict(zip(walk.tolist(), steps, strict=True))
    if params.exclusive_future and ctx.n_waiting:
        charge = _held_charges(ctx, owner)
        taken = is_pick & (owner[wr] >= 0) & (owner[wr] != pv)
        F[taken] = F[taken] - charge[wr[taken]]
    rc = ctx.ride_cost[pv]
    own_ride = is_pick & (rc > 0)
    if own_ride.any():
        F[own_ride] = F[own_ride] - _discounts(tau[own_ride] - ctx.t, ctx.lam_length) * rc[own_ride]
    pid = np.where(is_pick, ctx.wait_id[wr] if ctx.n_waiting else 0, ctx.onb_id[orw] if len(ctx.onb_id) else 0)
    idle = np.ones(ctx.n_vehicles, dtype=bool)
    if params.loaded_never_idle:
        idle[pv[~is_pick]] = False  # a drop pair is the vehicle's own: it is loaded
    sp = Subproblem(
        vehicles=ctx.veh_id, pair_vehicle=pv.astype(np.int64), pair_kind=pk.astype(np.int64),
        pair_passenger=pid.astype(np.int64), r=r, F=F, tau=tau, reward_mode=params.mode, idle=idle,
    )
    fut = functools.partial(future_lists, ctx, owner, np.arange(ctx.n_vehicles))
    routes = functools.partial(_routes, ctx, pv, pk, pid, steps_of)
    taus = functools.partial(_taus, ctx, pv, pk, pid, tau)
    return sp, BuildInfo(ctx.t, H, ctx, act, fut, ranks, routes, taus)  # type: ignore[arg-type]


def _target_dist(ctx: Context, ka: np.ndarray, ra: np.ndarray, kb: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """``d(c_a, c_b)`` elementwise for targets given as (kind, row) arrays; drop-drop within one vehicle."""
    out = np.empty(len(ka))
    for a_kind, b_kind in ((PICK, PICK), (PICK, DROP), (DROP, PICK), (DROP, DROP)):
        m = (ka == a_kind) & (kb == b_kind)
        if not m.any():
            continue
        x, y = ra[m], rb[m]
        if a_kind == PICK:
            out[m] = ctx.d_ww[x, y] if b_kind == PICK else ctx.d_wo[x, y]
        else:
            out[m] = ctx.d_ow[x, y] if b_kind == PICK else ctx.d_oo[x, y - ctx.onb_start[ctx.onb_veh[x]]]
    return out


_Step = tuple[Target, float, int, float, float]  # a route step: target, τ, load after it, reward, λ


def walk_routes(ctx: Context, vehicle: np.ndarray, kind: np.ndarray, row: np.ndarray, tau0: np.ndarray,
                futures: dict[int, tuple[Target, ...]]) -> tuple[np.ndarray, list[list[_Step]]]:
    """:func:`~rsopt.solvers.rhc.routes.future_route` of many pairs at once, one route step for all per round.

    Each round scores, for every pair still under way with two or more eligible targets, every
    eligible target's ``V̄`` in the simulated state (the same operations in the same order as the
    scalar :func:`~rsopt.solvers.rhc.values.simulated_vbar`, elementwise), takes the argmax (ties within the
    tolerance: the lowest canonical key), and moves. ``tau0`` is each pair's ``τ̂``. Returns ``F`` and
    the steps per pair.
    """
    n = len(vehicle)
    m_code = max(ctx.n_waiting, len(ctx.onb_id), 1)
    tmax = max(len(futures[k]) for k in vehicle.tolist())
    tk = np.full((n, tmax), -1, dtype=np.int64)
    tr = np.zeros((n, tmax), dtype=np.int64)
    for c, (k, g, r) in enumerate(zip(vehicle.tolist(), kind.tolist(), row.tolist(), strict=True)):
        rest = [h for h in futures[k] if h != (g, r)]
        if rest:
            tk[c, : len(rest)], tr[c, : len(rest)] = zip(*rest, strict=True)
    alive = tk >= 0
    cap = ctx.cap[vehicle]
    load = ctx.load[vehicle] + np.where(kind == PICK, 1, -1)
    cmax = ctx.d_oo.shape[1]
    slot_row = ctx.onb_start[vehicle][:, None] + np.arange(cmax)[None, :]
    ob = np.arange(cmax)[None, :] < ctx.load[vehicle][:, None]  # the onboard slots still on board
    ob &= ~((kind == DROP)[:, None] & (slot_row == row[:, None]))
    slot_row = np.where(ob, slot_row, 0)
    removed = np.full((n, 1 + cap.max(initial=0)), -1, dtype=np.int64)
    removed[:, 0] = np.where(kind == PICK, row, -1)
    n_removed = np.where(kind == PICK, 1, 0)
    pos_k, pos_r = kind.copy(), row.copy()
    tau = tau0.copy()
    total = np.zeros(n)
    speed = ctx.speed[vehicle]
    ride = ctx.ride_cost[vehicle]
    steps: list[list[_Step]] = [[] for _ in range(n)]
    mu = ctx.mu
    c_w, c_y = (1.0 - mu) / ctx.w_max, (1.0 - mu) / ctx.y_max
    # Look-ahead candidates of every target and their distance terms, once (the rounds gather from them).
    kw, ko = ctx.nb_w.shape[1], ctx.nb_o.shape[1]
    px_w = ctx.prox(np.take_along_axis(ctx.d_ww, ctx.nb_w, axis=1))
    px_o = ctx.prox(np.take_along_axis(ctx.d_ow, ctx.nb_o, axis=1))
    with np.errstate(invalid="ignore"):  # a route into a dead end has τ = inf: as in the scalar walk, no warning
        while True:
            elig = alive & ((tk == DROP) | (load < cap)[:, None])
            if ctx.deadlines:
                elig &= ~_late_picks(ctx, elig & (tk == PICK), pos_k, pos_r, tk, tr, tau, speed)
            count = elig.sum(axis=1)
            go = np.flatnonzero(count > 0)
            if len(go) == 0:
                break
            theta_j = np.argmax(elig[go], axis=1)  # the only eligible target where there is one
            multi = go[count[go] > 1]
            if len(multi):
                ec, ej = np.nonzero(elig[multi])
                ec = multi[ec]
                hk, hr = tk[ec, ej], tr[ec, ej]
                t_e = tau[ec]
                is_p = hk == PICK
                wr = np.where(is_p, hr, 0)
                orr = np.where(is_p, 0, hr)
                age = np.empty(len(ec))
                if is_p.any():
                    age[is_p] = (1.0 - mu) * (t_e[is_p] - ctx.phi[wr[is_p]]) / ctx.w_max
                if (~is_p).any():
                    age[~is_p] = (1.0 - mu) * (t_e[~is_p] - ctx.rho[orr[~is_p]]) / ctx.y_max
                d_to = _target_dist(ctx, pos_k[ec], pos_r[ec], hk, hr)
                best = np.zeros(len(ec))
                # Look-ahead pickups: the first n of h's neighbours not yet picked in the simulated route.
                n_take = np.where(is_p, cap[ec] - load[ec] - 1, cap[ec] - load[ec] + 1)
                kk = max(kw, ko)
                if kk and ctx.n_waiting:
                    nb = np.full((len(ec), kk), -1, dtype=np.int64)
                    px = np.zeros((len(ec), kk))
                    if kw and is_p.any():
                        nb[is_p, :kw] = ctx.nb_w[wr[is_p]]
                        px[is_p, :kw] = px_w[wr[is_p]]
                    if ko and (~is_p).any():
                        nb[~is_p, :ko] = ctx.nb_o[orr[~is_p]]
                        px[~is_p, :ko] = px_o[orr[~is_p]]
                    cand = nb >= 0
                    cand &= ~(nb[:, :, None] == removed[ec][:, None, :]).any(axis=2)
                    use = cand & (np.cumsum(cand, axis=1) <= n_take[:, None])
                    v = c_w * (t_e[:, None] - ctx.phi[np.maximum(nb, 0)]) + px
                    best = np.maximum(best, np.where(use, v, -np.inf).max(axis=1))
                if cmax:
                    srow = slot_row[ec]
                    sok = ob[ec] & ~((~is_p)[:, None] & (srow == hr[:, None]))
                    d_o = np.empty(srow.shape)
                    if is_p.any():
                        d_o[is_p] = ctx.d_wo[wr[is_p][:, None], srow[is_p]]
                    if (~is_p).any():
                        d_o[~is_p] = ctx.d_oo[orr[~is_p]]
                    v = c_y * (t_e[:, None] - ctx.rho[srow]) + ctx.prox(d_o)
                    best = np.maximum(best, np.where(sok, v, -np.inf).max(axis=1))
                val = age + ctx.prox(d_to) + best
                first = np.flatnonzero(np.r_[True, ec[1:] != ec[:-1]])
                top = np.maximum.reduceat(val, first)
                tol = tolerances(top)
                lens = np.diff(np.r_[first, len(ec)])
                ok = val >= np.repeat(top - tol, lens)
                code = np.where(ok, hk * m_code + hr, np.iinfo(np.int64).max)
                best_code = np.minimum.reduceat(code, first)
                pick_e = np.flatnonzero(code == np.repeat(best_code, lens))  # one entry per pair: codes are unique
                theta_j[np.searchsorted(go, ec[pick_e])] = ej[pick_e]
            th_k, th_r = tk[go, theta_j], tr[go, theta_j]
            tau[go] = tau[go] + _target_dist(ctx, pos_k[go], pos_r[go], th_k, th_r) / speed[go]
            lam = _discounts(tau[go] - ctx.t, ctx.lam_length)
            p = th_k == PICK
            rew = np.empty(len(go))
            if p.any():
                rew[p] = ctx.mu_w * (ctx.T - (tau[go][p] - ctx.phi_r[th_r[p]])) - ride[go][p]
            if (~p).any():
                rew[~p] = ctx.mu_y * (ctx.T - (tau[go][~p] - ctx.rho_r[th_r[~p]]))
            total[go] = total[go] + lam * rew
            pos_k[go], pos_r[go] = th_k, th_r
            alive[go, theta_j] = False
            load[go] = load[go] + np.where(p, 1, -1)
            gp = go[p]
            removed[gp, n_removed[gp]] = th_r[p]
            n_removed[gp] += 1
            gd = go[~p]
            ob[gd] &= slot_row[gd] != th_r[~p][:, None]
            for c, hk_, hr_, t_, ld, rw, lm in zip(go.tolist(), th_k.tolist(), th_r.tolist(), tau[go].tolist(),
                                                   load[go].tolist(), rew.tolist(), lam.tolist(), strict=True):
                steps[c].append(((hk_, hr_), t_, ld, rw, lm))
    return total, steps


def _late_picks(ctx: Context, cand: np.ndarray, pos_k: np.ndarray, pos_r: np.ndarray, tk: np.ndarray,
                tr: np.ndarray, tau: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Of the route entries ``cand`` (pickups), those the pair would reach after the pickup deadline.

    The same arithmetic as the scalar walk's test (``τ + d/v`` against the deadline plus
    :data:`~rsopt.solvers.rhc.context.DEADLINE_TOL_S`), elementwise.
    """
    c, e = np.nonzero(cand)
    late = np.zeros(cand.shape, dtype=bool)
    if len(c):
        arrive = tau[c] + _target_dist(ctx, pos_k[c], pos_r[c], tk[c, e], tr[c, e]) / speed[c]
        late[c, e] = arrive > ctx.pick_deadline[tr[c, e]] + DEADLINE_TOL_S
    return late


def future_lists(ctx: Context, owner: np.ndarray, vehicles: np.ndarray) -> dict[int, tuple[Target, ...]]:
    """``T_{k,j}`` of the given vehicles: own drops, then the owned pickups in ascending row."""
    out: dict[int, tuple[Target, ...]] = {}
    held = np.flatnonzero(owner >= 0)
    by = held[np.argsort(owner[held], kind="stable")]
    so = owner[by]
    lo = np.searchsorted(so, vehicles, side="left").tolist()
    hi = np.searchsorted(so, vehicles, side="right").tolist()
    rows = by.tolist()
    starts, loads = ctx.onb_start[vehicles].tolist(), ctx.load[vehicles].tolist()
    for k, s, ld, a, b in zip(vehicles.tolist(), starts, loads, lo, hi, strict=True):
        out[k] = tuple([(DROP, o) for o in range(s, s + ld)] + [(PICK, x) for x in rows[a:b]])
    return out


def _held_charges(ctx: Context, owner: np.ndarray) -> np.ndarray:
    """:func:`~rsopt.solvers.rhc.routes.held_pickup_charges`' charge, from the owners of the waiting rows."""
    charge = np.zeros(ctx.n_waiting)
    rows = np.flatnonzero(owner >= 0)
    if len(rows):
        h = owner[rows]
        tau = ctx.t + ctx.d_vw[h, rows] / ctx.speed[h]
        rew = ctx.mu_w * (ctx.T - (tau - ctx.phi_r[rows]))
        charge[rows] = _discounts(tau - ctx.t, ctx.lam_length) * rew
    return charge


def _stops(pk: np.ndarray, pid: np.ndarray) -> list[Stop]:
    return [Stop.pick(i) if g == PICK else Stop.drop(i) for g, i in zip(pk.tolist(), pid.tolist(), strict=True)]


def _routes(ctx: Context, pv: np.ndarray, pk: np.ndarray, pid: np.ndarray,
            steps_of: dict[int, list[_Step]],
            ) -> dict[tuple[int, Stop], tuple[RouteStep, ...]]:
    vid = ctx.veh_id[pv].tolist()
    return {(j, s): tuple(RouteStep(ctx.stop(h), tau, load, rew, lam) for h, tau, load, rew, lam in steps_of.get(c, ()))
            for c, (j, s) in enumerate(zip(vid, _stops(pk, pid), strict=True))}


def _taus(ctx: Context, pv: np.ndarray, pk: np.ndarray, pid: np.ndarray,
          tau: np.ndarray) -> dict[tuple[int, Stop], float]:
    vid = ctx.veh_id[pv].tolist()
    return {(j, s): x for j, s, x in zip(vid, _stops(pk, pid), tau.tolist(), strict=True)}

