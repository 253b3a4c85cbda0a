"""Algorithm 1 of Chen & Cassandras, step by step: from a state to the per-event subproblem (spec §2).

Every step is a function of a :class:`Context` (the state at ``t_k`` as arrays, with its distance
tables and the parameters), so each can be tested on its own:

1. :func:`planning_horizon` — ``H_k`` over the feasible targets ``Φ_j`` at positive distance (eq. 11-12, A6).
2. :func:`horizon_points` — the horizon points ``F_j`` on the directed graph (A11);
   :func:`active_targets` — the active target sets ``S_j`` from the travel values ``V̄`` (eq. 13-18).
3. :func:`priority_ranks`, :func:`future_sets` — relative responsibility, ranks and the capacity
   cascade into one future set ``T_{k,j}`` per vehicle (eq. 19-24, A22-A23);
   :func:`future_route` — the ordered future route of a pair and its reward ``F_{j,g}`` (eq. 25-27).
4. :func:`immediate_reward` — ``r_{j,g}``; :func:`build_subproblem` assembles the
   :class:`~solvers.subproblem.Subproblem` a solver then optimises.

:func:`threshold_rule` is the switching rule for new requests (eq. 28).

Targets are addressed inside by rows of two tables: the waiting passengers (``pick``, ascending id)
and the onboard passengers (``drop``, ascending ``(vehicle, id)``). Distances between those points
are tabulated once per epoch with numpy; only the short per-pair future routes are walked in Python.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Objective, StateView, Stop, StopKind
from rsopt.core.network import Point, RoadNetwork
from rsopt.core.tolerance import tolerance, tolerances
from solvers.rhc_params import RHCParams
from solvers.subproblem import Subproblem

#: Meters: a target closer than this to a vehicle is "at" the vehicle (A6).
ZERO_M = 1e-9
_DROP, _PICK = 0, 1  # target kinds; their order is the canonical key order (spec §0)
_ROW_CHUNK = 2_000_000  # matrix cells per chunk when scoring horizon points (bounds memory at 1,000 vehicles)

Target = tuple[int, int]  # (kind, row): a drop (onboard row) or a pick (waiting row)


# ============================================================================ small pure pieces
def responsibility(dbar: np.ndarray | float, gamma: float) -> np.ndarray:
    """The relative responsibility ``p(d̄)`` (eq. 22): 1 up to ``Γ``, linear to 0 at ``1 − Γ``.

    As printed (A26): continuous, non-increasing, ``p(Γ) = 1`` and ``p(1 − Γ) = 0``.
    """
    d = np.asarray(dbar, dtype=np.float64)
    # Piecewise as printed, so that the end points are exact (the linear piece alone rounds there).
    mid = np.clip((1.0 - gamma - d) / (1.0 - 2.0 * gamma), 0.0, 1.0)
    return np.where(d <= gamma, 1.0, np.where(d >= 1.0 - gamma, 0.0, mid))


def discount(delta: float, length: float) -> float:
    """``λ(Δ) = exp(−Δ/Λ)`` (A29); ``Λ = inf`` gives ``λ ≡ 1``."""
    return 1.0 if math.isinf(length) else math.exp(-delta / length)


@dataclass(frozen=True, eq=False)
class _Ends:
    """Where paths from and to a list of points leave and enter the junction graph."""

    exit_node: np.ndarray
    pre: np.ndarray
    entry_node: np.ndarray
    post: np.ndarray
    edge: np.ndarray
    offset: np.ndarray


def _ends(net: RoadNetwork, pts: Sequence[Point]) -> _Ends:
    if not len(pts):
        return _ends_of(net, np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    node, edge, off = zip(*pts, strict=True)
    return _ends_of(net, np.array(node, dtype=np.int64), np.array(edge, dtype=np.int64),
                    np.array(off, dtype=np.float64))


def _ends_of(net: RoadNetwork, node: np.ndarray, edge: np.ndarray, off: np.ndarray) -> _Ends:
    """:class:`_Ends` of points given as arrays (junction, edge, offset)."""
    n = len(node)
    on_edge = edge >= 0
    e = np.where(on_edge, edge, 0)
    length = net.edge_length[e] if n else np.zeros(0)
    return _Ends(
        exit_node=np.where(on_edge, net.edge_to[e] if n else e, node),
        pre=np.where(on_edge, length - off, 0.0),
        entry_node=np.where(on_edge, net.edge_from[e] if n else e, node),
        post=np.where(on_edge, off, 0.0),
        edge=edge,
        offset=off,
    )


def _sub_ends(e: _Ends, idx: np.ndarray) -> _Ends:
    return _Ends(e.exit_node[idx], e.pre[idx], e.entry_node[idx], e.post[idx], e.edge[idx], e.offset[idx])


def _dmat(net: RoadNetwork, a: _Ends, b: _Ends) -> np.ndarray:
    """``d(x, y)`` for every ``x`` of ``a`` and ``y`` of ``b`` (spec §0: no U-turns mid-edge)."""
    out = a.pre[:, None] + net.dist[a.exit_node[:, None], b.entry_node[None, :]] + b.post[None, :]
    same = (a.edge[:, None] >= 0) & (a.edge[:, None] == b.edge[None, :])
    if same.any():
        gap = b.offset[None, :] - a.offset[:, None]
        out = np.where(same & (gap >= 0), gap, out)
    return out


def _dpair(net: RoadNetwork, a: _Ends, b: _Ends) -> np.ndarray:
    """``d(x_k, y_k)`` elementwise for two equally long lists of points."""
    out = a.pre + net.dist[a.exit_node, b.entry_node] + b.post
    gap = b.offset - a.offset
    return np.where((a.edge >= 0) & (a.edge == b.edge) & (gap >= 0), gap, out)


def pair_distances(net: RoadNetwork, xs: Sequence[Point], ys: Sequence[Point]) -> np.ndarray:
    """``d(xs[k], ys[k])`` for every ``k``, vectorized (the diagonal of ``distance_matrix``)."""
    if len(xs) != len(ys):
        raise ValueError("pair_distances needs two lists of equal length")
    return _dpair(net, _ends(net, xs), _ends(net, ys))


def out_degrees(net: RoadNetwork) -> np.ndarray:
    """Number of edges leaving every junction (0 marks a dead end)."""
    return np.bincount(net.edge_from, minlength=net.n_nodes)


def horizon_points(
    net: RoadNetwork, x: Point, radius: float, *, out_degree: np.ndarray | None = None
) -> tuple[Point, ...]:
    """The horizon points ``F_j`` at distance ``radius`` from ``x`` (spec §2.3, A11).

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


# ============================================================================ the state as arrays
@dataclass(frozen=True, eq=False)
class Context:
    """The state at ``t_k`` as arrays, its distance tables, and the constants every step reads.

    Vehicle index ``k`` is the position in ``veh_id`` (ascending ids). Waiting row ``w`` is the
    position in ``wait_id`` (ascending). Onboard row ``o`` is the position in ``onb_id``, sorted by
    ``(vehicle index, id)``; vehicle ``k``'s onboard rows are ``onb_start[k] : onb_start[k] + load[k]``.
    """

    t: float
    net: RoadNetwork
    # constants
    mu: float
    D: float
    w_max: float
    y_max: float
    mu_w: float
    mu_y: float
    T: float
    lam_length: float
    # vehicles
    veh_id: np.ndarray
    veh_pos: tuple[Point, ...]
    load: np.ndarray
    cap: np.ndarray
    speed: np.ndarray
    can_pick: np.ndarray  # load < capacity and not leaving
    veh_target: tuple[Stop | None, ...]
    onb_start: np.ndarray
    # waiting passengers
    wait_id: np.ndarray
    wait_origin: tuple[Point, ...]
    phi: np.ndarray
    # onboard passengers
    onb_id: np.ndarray
    onb_veh: np.ndarray
    onb_dest: tuple[Point, ...]
    rho: np.ndarray
    # distances: vehicle -> origin, own vehicle -> destination, between target points
    d_vw: np.ndarray  # (A, W)
    d_vo: np.ndarray  # (O,)
    d_ww: np.ndarray  # (W, W) origin -> origin
    d_wo: np.ndarray  # (W, O) origin -> destination
    d_ow: np.ndarray  # (O, W) destination -> origin
    d_oo: np.ndarray  # (O, Cmax) destination -> destination of the same vehicle's k-th onboard
    nb_w: np.ndarray  # (W, K) other waiting rows by (d(o_i, o_l), l)
    nb_o: np.ndarray  # (O, K) waiting rows by (d(r_i, o_l), l)
    wait_row: Mapping[int, int]
    onb_row: Mapping[int, int]
    ride_cost: np.ndarray  # (A,) ride_charge·μ_y·Ŷ_j: what a pickup's own ride is charged, undiscounted
    # where paths from and to the vehicles, waiting origins and onboard destinations meet the graph
    ends_v: _Ends
    ends_w: _Ends
    ends_o: _Ends

    @property
    def n_vehicles(self) -> int:
        return len(self.veh_id)

    @property
    def n_waiting(self) -> int:
        return len(self.wait_id)

    # ------------------------------------------------------------------ target helpers
    def stop(self, g: Target) -> Stop:
        kind, row = g
        return Stop.drop(int(self.onb_id[row])) if kind == _DROP else Stop.pick(int(self.wait_id[row]))

    def key(self, g: Target) -> tuple[int, int]:
        """The canonical key of spec §0: drops ``(0, i)`` before picks ``(1, i)``."""
        kind, row = g
        return (kind, int(self.onb_id[row]) if kind == _DROP else int(self.wait_id[row]))

    def target_of(self, k: int, stop: Stop) -> Target:
        """The (kind, row) of ``stop`` as a target of vehicle index ``k``."""
        i = int(stop.passenger)
        if stop.kind is StopKind.PICK:
            if i not in self.wait_row:
                raise InputError(f"pick {i}: passenger {i} is not waiting")
            return (_PICK, self.wait_row[i])
        row = self.onb_row.get(i, -1)
        if row < 0 or int(self.onb_veh[row]) != k:
            raise InputError(f"drop {i}: passenger {i} is not on board vehicle {int(self.veh_id[k])}")
        return (_DROP, row)

    def onboard_rows(self, k: int) -> range:
        s = int(self.onb_start[k])
        return range(s, s + int(self.load[k]))

    def dist_from_vehicle(self, k: int, g: Target) -> float:
        kind, row = g
        return float(self.d_vo[row]) if kind == _DROP else float(self.d_vw[k, row])

    def dist_between(self, a: Target, b: Target) -> float:
        """``d(c_a, c_b)`` between two target points (drops of one vehicle only)."""
        (ka, ra), (kb, rb) = a, b
        if ka == _PICK:
            return float(self.d_ww[ra, rb]) if kb == _PICK else float(self.d_wo[ra, rb])
        if kb == _PICK:
            return float(self.d_ow[ra, rb])
        return float(self.d_oo[ra, rb - int(self.onb_start[self.onb_veh[ra]])])

    def feasible(self, k: int) -> list[Target]:
        """``Φ_j`` (spec §2.2): own drops, and every waiting pickup if the vehicle can pick."""
        out: list[Target] = [(_DROP, o) for o in self.onboard_rows(k)]
        if self.can_pick[k]:
            out.extend((_PICK, w) for w in range(self.n_waiting))
        return out

    # ------------------------------------------------------------------ value pieces
    def prox(self, d: np.ndarray | float) -> np.ndarray:
        """The distance term ``μ·max(0, D − d)/D`` of eq. 13-14 (clamped, A18)."""
        return self.mu * np.maximum(0.0, self.D - np.asarray(d, dtype=np.float64)) / self.D

    def age_w(self, t: float) -> np.ndarray:
        """The waiting term ``(1 − μ)(t − φ_i)/W_max`` of every waiting passenger (not clamped)."""
        return (1.0 - self.mu) * (t - self.phi) / self.w_max

    def age_o(self, t: float) -> np.ndarray:
        """The riding term ``(1 − μ)(t − ρ_i)/Y_max`` of every onboard passenger (not clamped)."""
        return (1.0 - self.mu) * (t - self.rho) / self.y_max

    def reward(self, g: Target, tau: float) -> float:
        """``rew(g, τ)``: ``μ_w(T − (τ − φ))`` for a pickup, ``μ_y(T − (τ − ρ))`` for a drop-off."""
        kind, row = g
        if kind == _PICK:
            return self.mu_w * (self.T - (tau - float(self.phi[row])))
        return self.mu_y * (self.T - (tau - float(self.rho[row])))


def make_context(state: StateView, params: RHCParams, objective: Objective) -> Context:
    """Tabulate the state at ``t_k``: positions, loads, passengers and all distances the steps read."""
    net = state.network
    t = float(state.time)
    vids = sorted(state.vehicles)
    a = len(vids)
    # One pass over the fleet (it is read at every epoch, for every vehicle).
    fleet = list(zip(*[(v.load, v.capacity, v.speed, v.leaving, v.position, v.onboard, v.plan)
                      for v in map(state.vehicles.__getitem__, vids)], strict=True)) or [()] * 7
    load = np.array(fleet[0], dtype=np.int64)
    cap = np.array(fleet[1], dtype=np.int64)
    speed = np.array(fleet[2], dtype=np.float64)
    if a and not (np.all(np.isfinite(speed)) and speed.min() > 0):
        raise InputError("RHC state: every vehicle speed must be finite and > 0")
    n_onb = np.array([len(x) for x in fleet[5]], dtype=np.int64)
    bad = np.flatnonzero((n_onb != load) | (load > cap))
    if len(bad):
        k = int(bad[0])
        raise InputError(f"RHC state: vehicle {vids[k]} has load {load[k]} but {n_onb[k]} on board")
    leaving = np.array(fleet[3], dtype=bool)
    can_pick = (load < cap) & ~leaving
    veh_pos: tuple[Point, ...] = tuple(fleet[4])

    wids = sorted(state.waiting)
    wait = [state.waiting[i] for i in wids]
    phi = np.array([p.request_time for p in wait], dtype=np.float64)
    worig = tuple(p.origin for p in wait)

    onb_veh = np.repeat(np.arange(a, dtype=np.int64), load)  # rows by (vehicle index, id)
    onb_ids = [int(i) for ob in fleet[5] for i in sorted(ob)]
    onb_id = np.array(onb_ids, dtype=np.int64)
    passengers = [state.onboard.get(i) for i in onb_ids]
    for i, p in zip(onb_ids, passengers, strict=True):
        if p is None or p.destination is None:
            raise InputError(f"RHC state: onboard passenger {i} has no known destination")
    odest: list[Point] = [p.destination for p in passengers]  # type: ignore[union-attr,misc]
    rho = np.array([p.pickup_time for p in passengers], dtype=np.float64)  # type: ignore[union-attr]
    if len(onb_ids) and not np.all(np.isfinite(rho)):
        raise InputError("RHC state: an onboard passenger has no pickup time")
    onb_start = np.concatenate([[0], np.cumsum(load)[:-1]]).astype(np.int64) if a else np.zeros(0, np.int64)

    ev = _ends(net, veh_pos)
    ew = _ends(net, worig)
    eo = _ends(net, odest)
    d_vw = _dmat(net, ev, ew)
    if len(onb_ids):
        d_vo = _dpair(net, _sub_ends(ev, onb_veh), eo)
    else:
        d_vo = np.zeros(0)
    d_ww = _dmat(net, ew, ew)
    d_wo = _dmat(net, ew, eo)
    d_ow = _dmat(net, eo, ew)
    cmax = int(load.max()) if a else 0
    d_oo = np.full((len(onb_ids), cmax), np.inf)
    if len(onb_ids) and cmax:
        counts = load[onb_veh]
        rows = np.repeat(np.arange(len(onb_ids)), counts)
        local = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)  # 0..load-1 per row
        cols = onb_start[onb_veh[rows]] + local
        d_oo[rows, local] = _dpair(net, _sub_ends(eo, rows), _sub_ends(eo, cols))

    # Look-ahead sets R need the n <= C+1 nearest pickups, and a future route removes at most C of
    # them from the pool: 2C+2 neighbours per target are always enough.
    c_all = int(cap.max()) if a else 1
    k_nb = 2 * c_all + 2
    w = len(wids)
    if w > 1:
        order = np.argsort(d_ww, axis=1, kind="stable")  # ties by id: columns are in ascending id
        nb_w = order[order != np.arange(w)[:, None]].reshape(w, w - 1)[:, :k_nb]
    else:
        nb_w = np.zeros((w, 0), dtype=np.int64)
    nb_o = np.argsort(d_ow, axis=1, kind="stable")[:, :k_nb] if w else np.zeros((len(onb_ids), 0), np.int64)

    D = params.distance_scale(net)
    ride_cost = np.zeros(a)
    if params.ride_charge > 0 and a:
        ride_cost = params.ride_charge * objective.mu_y * mean_ride_m(state, D) / speed

    return Context(
        t=t, net=net, mu=params.mu, D=D, w_max=objective.w_max,
        y_max=objective.y_max, mu_w=objective.mu_w, mu_y=objective.mu_y, T=objective.horizon_T,
        lam_length=params.discount_length(objective),
        veh_id=np.array(vids, dtype=np.int64), veh_pos=veh_pos, load=load, cap=cap, speed=speed,
        can_pick=can_pick, veh_target=tuple(p[0] if p else None for p in fleet[6]), onb_start=onb_start,
        wait_id=np.array(wids, dtype=np.int64), wait_origin=worig, phi=phi,
        onb_id=onb_id, onb_veh=onb_veh, onb_dest=tuple(odest), rho=rho,
        d_vw=d_vw, d_vo=d_vo, d_ww=d_ww, d_wo=d_wo, d_ow=d_ow, d_oo=d_oo, nb_w=nb_w, nb_o=nb_o,
        wait_row=dict(zip(map(int, wids), range(len(wids)), strict=True)),
        onb_row=dict(zip(onb_ids, range(len(onb_ids)), strict=True)),
        ride_cost=ride_cost, ends_v=ev, ends_w=ew, ends_o=eo,
    )


def mean_ride_m(state: StateView, D: float) -> float:
    """The mean direct ride ``d(o_i, r_i)`` of the passengers on board the fleet, in meters; ``D/2`` if none.

    The estimate of an unknown ride for ``ride_charge`` (A31): destinations are revealed at pickup
    (A17), so the rides in progress are the sample at hand. Passengers on board are more often the
    long rides (they stay on board longer), so it errs long.
    """
    starts: list[Point] = []
    ends: list[Point] = []
    for p in state.onboard.values():
        if p.destination is not None:
            starts.append(p.origin)
            ends.append(p.destination)
    if not starts:
        return D / 2.0
    d = pair_distances(state.network, starts, ends)
    d = d[np.isfinite(d)]
    return float(d.mean()) if len(d) else D / 2.0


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


# ============================================================================ step 2: travel values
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
    if kind == _PICK:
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
        if kind == _DROP and o == row:
            continue
        d = ctx.dist_between(h, (_DROP, o))
        best = max(best, c_y * (t - float(ctx.rho[o])) + ctx.mu * max(0.0, ctx.D - d) / ctx.D)
    return best


def _vbar_sim(
    ctx: Context, k: int, h: Target, d_to: float, t: float, load: int, ob: Sequence[int], removed: set[int]
) -> float:
    kind, row = h
    age = (
        (1.0 - ctx.mu) * (t - float(ctx.phi[row])) / ctx.w_max
        if kind == _PICK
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
    c = ctx.onb_dest[h[1]] if h[0] == _DROP else ctx.wait_origin[h[1]]
    return _vbar_sim(ctx, k, h, ctx.net.distance(x, c), t, n_load, ob, removed)


# ============================================================================ step 2c: S_j (eq. 18)
@dataclass(frozen=True)
class ActiveSets:
    """Per vehicle index: the horizon points, the raw argmax set and the active set ``S_j``."""

    points: dict[int, tuple[Point, ...]]
    raw: dict[int, tuple[Target, ...]]
    active: dict[int, tuple[Target, ...]]


def active_targets(ctx: Context, H: float, *, sticky: bool = False, own_drop: bool = False) -> ActiveSets:
    """The active target sets ``S_j`` (spec §2.5, A6, A12).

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
        zero.setdefault(int(k), set()).add((_PICK, int(w)))
    for o in np.flatnonzero(ctx.d_vo <= ZERO_M):
        zero.setdefault(int(ctx.onb_veh[o]), set()).add((_DROP, int(o)))
    for k in range(a):
        s = set(active.get(k, ())) | zero.get(k, set())
        u = ctx.veh_target[k]
        if sticky and u is not None:
            g = _feasible_target(ctx, k, u)
            if g is not None and math.isfinite(ctx.dist_from_vehicle(k, g)):
                s.add(g)
        if own_drop and ctx.load[k] > 0 and not any(g[0] == _DROP for g in s):
            g = _best_own_drop(ctx, k, ctx.t + H if math.isfinite(H) else ctx.t)
            if g is not None:
                s.add(g)
        active[k] = tuple(sorted(s, key=ctx.key))
    return ActiveSets(points, raw, active)


def _own_drop_values(ctx: Context, t: float) -> np.ndarray:
    """``V̄`` of every onboard passenger's drop for its own vehicle at ``(x_j, t)``, shape (O,)."""
    return ctx.age_o(t) + ctx.prox(ctx.d_vo) + drop_bonus(ctx, t)


def _best_own_drop(ctx: Context, k: int, t: float) -> Target | None:
    """The reachable drop of vehicle index ``k`` of largest ``V̄`` at ``(x_j, t)``; ties: lowest id."""
    rows = np.array(ctx.onboard_rows(k), dtype=np.int64)
    rows = rows[np.isfinite(ctx.d_vo[rows])]
    if len(rows) == 0:
        return None
    v = _own_drop_values(ctx, t)[rows]
    best = float(v.max())
    return (_DROP, int(rows[np.flatnonzero(v >= best - tolerance(best))[0]]))


def _feasible_target(ctx: Context, k: int, stop: Stop) -> Target | None:
    """``stop`` as a target of ``Φ_j`` for vehicle index ``k``, or None when it is not in ``Φ_j``."""
    if stop.kind is StopKind.PICK:
        row = ctx.wait_row.get(int(stop.passenger), -1)
        return (_PICK, row) if row >= 0 and ctx.can_pick[k] else None
    row = ctx.onb_row.get(int(stop.passenger), -1)
    return (_DROP, row) if row >= 0 and int(ctx.onb_veh[row]) == k else None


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
        if chunk and (rows + len(points[k])) * per_row > _ROW_CHUNK:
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
        vdrop, vpick, orow = point_values(ctx, fv, _ends(ctx.net, [p for k in grp for p in points[k]]), at)
        m = np.concatenate([vdrop, vpick], axis=1)
        _collect_ties(m, fv, cmax, orow, raw_sets)
        # Fallback (spec §2.5) for vehicles that cannot pick: their Φ holds only drops.
        nopick = ~ctx.can_pick[fv]
        if nopick.any() and cmax:
            _collect_ties(np.where(nopick[:, None], vdrop, -np.inf), fv, cmax, orow, fb_sets)
    for k in need:
        got = raw_sets.get(k, set())
        raw[k] = tuple(sorted(got, key=ctx.key))
        feas = {g for g in got if g[0] == _DROP or ctx.can_pick[k]}
        if not feas:  # Φ_j is not empty here (k is in need), so the fallback has candidates
            feas = fb_sets.get(k, set())
        active[k] = tuple(sorted(feas, key=ctx.key))


@dataclass(frozen=True, eq=False)
class PointTerms:
    """What ``V̄`` at the horizon points reads besides the points: bonuses and ages at ``t_k + H_k``."""

    pick_bonus: np.ndarray  # (A, W)
    drop_bonus: np.ndarray  # (O,)
    age_w: np.ndarray  # (W,)
    age_o: np.ndarray  # (O,)


def point_terms(ctx: Context, t: float) -> PointTerms:
    return PointTerms(pick_bonus(ctx, t), drop_bonus(ctx, t), ctx.age_w(t), ctx.age_o(t))


def point_values(ctx: Context, fv: np.ndarray, ef: _Ends, at: PointTerms) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
        od = _sub_ends(ctx.ends_o, orow.ravel())
        fa = _sub_ends(ef, np.repeat(np.arange(n), cmax))
        d_fo = _dpair(ctx.net, fa, od).reshape(n, cmax)
        reach = valid & np.isfinite(ctx.d_vo[orow])
        vdrop = np.where(reach, at.age_o[orow] + ctx.prox(d_fo) + at.drop_bonus[orow], -np.inf)
    else:
        vdrop = np.zeros((n, 0))
    if w:
        d_fw = _dmat(ctx.net, ef, ctx.ends_w)
        vpick = at.age_w[None, :] + ctx.prox(d_fw) + at.pick_bonus[fv]
        vpick = np.where(np.isfinite(ctx.d_vw[fv]), vpick, -np.inf)
    else:
        vpick = np.zeros((n, 0))
    return vdrop, vpick, orow


def _collect_ties(m: np.ndarray, fv: np.ndarray, cmax: int, orow: np.ndarray, out: dict[int, set[Target]]) -> None:
    if m.shape[1] == 0:
        return
    best = m.max(axis=1)
    ok = np.isfinite(best)
    tol = tolerances(np.where(ok, best, 0.0))
    hit = (m >= (best - tol)[:, None]) & ok[:, None]
    for r, c in zip(*np.nonzero(hit), strict=True):
        k = int(fv[r])
        g: Target = (_DROP, int(orow[r, c])) if c < cmax else (_PICK, int(c - cmax))
        out.setdefault(k, set()).add(g)


# ============================================================================ step 3: T-sets, routes
def priority_ranks(ctx: Context, b: int, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """Priority ranks of the vehicles for every waiting passenger (spec §2.6, eq. 19-24, A22).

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
        drops = [(_DROP, o) for o in ctx.onboard_rows(k)]
        picks = [(_PICK, int(r)) for r in np.flatnonzero(owner == k)]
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
    """
    tau = ctx.t + ctx.dist_from_vehicle(k, g) / float(ctx.speed[k])
    kind, row = g
    cap = int(ctx.cap[k])
    load = int(ctx.load[k]) + (1 if kind == _PICK else -1)
    ob = [o for o in ctx.onboard_rows(k) if not (kind == _DROP and o == row)]
    removed = {row} if kind == _PICK else set()
    rem = [h for h in future if h != g]
    pos = g
    total = 0.0
    steps: list[RouteStep] = []
    v = float(ctx.speed[k])
    while True:
        eligible = [h for h in rem if h[0] == _DROP or load < cap]
        if not eligible:
            break
        vals = [_vbar_sim(ctx, k, h, ctx.dist_between(pos, h), tau, load, ob, removed) for h in eligible]
        best = max(vals)
        tol = tolerance(best)
        theta = min((h for h, val in zip(eligible, vals, strict=True) if val >= best - tol), key=ctx.key)
        tau = tau + ctx.dist_between(pos, theta) / v
        lam = discount(tau - ctx.t, ctx.lam_length)
        rew = ctx.reward(theta, tau)
        if theta[0] == _PICK:
            rew -= float(ctx.ride_cost[k])  # the picked passenger's own ride (A31, ride_charge)
        total += lam * rew
        pos = theta
        rem.remove(theta)
        if theta[0] == _PICK:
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
            if kind == _PICK:
                holder[row] = q
    for w_row in np.flatnonzero(holder >= 0):
        row, h = int(w_row), int(holder[w_row])
        tau = ctx.t + float(ctx.d_vw[h, row]) / float(ctx.speed[h])
        charge[row] = discount(tau - ctx.t, ctx.lam_length) * ctx.reward((_PICK, row), tau)
    return holder, charge


# ============================================================================ step 4: r, subproblem
def immediate_reward(ctx: Context, k: int, g: Target) -> tuple[float, float]:
    """``(r_{j,g}, τ̂_{j,g})``: the reward of reaching ``g`` at ``τ̂ = t_k + d(x_j, c_g)/v_j``."""
    tau = ctx.t + ctx.dist_from_vehicle(k, g) / float(ctx.speed[k])
    return ctx.reward(g, tau), tau


_Routes = dict[tuple[int, Stop], tuple[RouteStep, ...]]


class BuildInfo:
    """What the builder found, by vehicle id, for logs and tests.

    The sets by vehicle id are assembled on first access: the controller itself reads only ``H``
    and ``context``, and listing every set as :class:`Stop` objects costs as much as a quarter of
    a build at 1,000 vehicles. ``fut``, ``routes`` and ``tau`` may be given as functions that make
    them (the fast path's), called on first access.
    """

    def __init__(
        self,
        time: float,
        H: float,
        context: Context,
        act: ActiveSets,
        fut: Mapping[int, tuple[Target, ...]] | Callable[[], Mapping[int, tuple[Target, ...]]],
        ranks: np.ndarray,
        routes: _Routes | Callable[[], _Routes],
        tau: dict[tuple[int, Stop], float] | Callable[[], dict[tuple[int, Stop], float]],
    ) -> None:
        self.time = time
        self.H = H
        self.context = context
        self._act = act
        self._sources = {"fut": fut, "routes": routes, "tau": tau}
        self._ranks = ranks
        self._vid = [int(j) for j in context.veh_id]

    def _made(self, name: str) -> Any:
        src = self._sources[name]
        return src() if callable(src) else src

    @functools.cached_property
    def routes(self) -> dict[tuple[int, Stop], tuple[RouteStep, ...]]:
        """The simulated future route of every pair, by (vehicle id, target)."""
        return self._made("routes")

    @functools.cached_property
    def tau(self) -> dict[tuple[int, Stop], float]:
        """``τ̂_{j,g}`` of every pair, by (vehicle id, target)."""
        return self._made("tau")

    def _by_id(self, sets: Mapping[int, Sequence[Target]]) -> dict[int, tuple[Stop, ...]]:
        ctx = self.context
        return {self._vid[k]: tuple(ctx.stop(g) for g in s) for k, s in sets.items()}

    @functools.cached_property
    def horizon_points(self) -> dict[int, tuple[Point, ...]]:
        return {self._vid[k]: pts for k, pts in self._act.points.items()}

    @functools.cached_property
    def raw_active(self) -> dict[int, tuple[Stop, ...]]:
        return self._by_id(self._act.raw)

    @functools.cached_property
    def active(self) -> dict[int, tuple[Stop, ...]]:
        return self._by_id(self._act.active)

    @functools.cached_property
    def future(self) -> dict[int, tuple[Stop, ...]]:
        return self._by_id(self._made("fut"))

    @functools.cached_property
    def ranks(self) -> dict[int, tuple[int, ...]]:
        """Waiting passenger id -> vehicle ids by rank."""
        vid, ctx = self._vid, self.context
        return {int(ctx.wait_id[w]): tuple(vid[int(k)] for k in self._ranks[w] if k >= 0) for w in range(ctx.n_waiting)}

    def feasible(self, j: int) -> tuple[Stop, ...]:
        """``Φ_j`` of vehicle id ``j`` (computed on demand: it lists every waiting passenger)."""
        ctx = self.context
        k = int(np.searchsorted(ctx.veh_id, j))
        if k >= ctx.n_vehicles or int(ctx.veh_id[k]) != j:
            raise KeyError(j)
        return tuple(ctx.stop(g) for g in ctx.feasible(k))


def build_subproblem(
    state: StateView,
    params: RHCParams,
    objective: Objective,
    *,
    ctx: Context | None = None,
    reference: bool = False,
) -> tuple[Subproblem, BuildInfo]:
    """Algorithm 1, steps 1-4: the subproblem of the full solve at ``state.time`` (spec §2.2-2.7).

    By default the vectorized fast path of :mod:`solvers.rhc_fast` computes it; ``reference`` runs the
    straightforward steps of this module instead (the equivalence tests compare the two: the same
    subproblem, bit for bit).

    Returns
    -------
    The :class:`Subproblem` (pairs in canonical order) and a :class:`BuildInfo` with ``H_k``, the
    sets ``Φ_j``, ``F_j``, ``S_j``, ``T_{k,j}`` and every pair's simulated future route.
    """
    ctx = make_context(state, params, objective) if ctx is None else ctx
    if not reference:
        from solvers.rhc_fast import build_fast  # it builds on this module's steps

        return build_fast(ctx, params)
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
            if params.exclusive_future and g[0] == _PICK and int(holder[g[1]]) not in (-1, k):
                f -= float(charge[g[1]])
            if g[0] == _PICK and ctx.ride_cost[k] > 0:  # its own ride (A31, ride_charge)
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
            if ctx.load[k] > 0 and any(g[0] == _DROP for g in active.get(k, ())):
                idle[k] = False
    return idle


# ============================================================================ eq. 28: threshold rule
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
    """Eq. 28 (spec §2.8, A2-A4) for new passengers in ascending id, one after the other.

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
