"""The epoch's tables: the state at ``t_k`` as arrays, and the distances every step of Algorithm 1 reads.

Targets are addressed by rows of two tables: the waiting passengers (``pick``, ascending id) and the
onboard passengers (``drop``, ascending ``(vehicle, id)``). Distances between those points are
tabulated once per epoch with numpy (:func:`make_context`); the steps (:mod:`rsopt.solvers.rhc.horizon`,
:mod:`~rsopt.solvers.rhc.values`, :mod:`~rsopt.solvers.rhc.active`, :mod:`~rsopt.solvers.rhc.routes`) read them.

Service guarantees (``make_context(..., deadlines=True)``, when the run's limits are active) are applied
here, once, so that both builds and every solver see the same restricted subproblem:

- a waiting passenger whom no vehicle in service can reach by its pickup deadline even in the best case
  (a vehicle with a free seat driving straight to it; a full one after its nearest drop-off) is left out
  of the tables and listed in ``rejected`` (the policy rejects it);
- a pickup ``(j, i)`` is *admissible* when ``j`` reaches ``o_i`` by ``i``'s pickup deadline and, from
  there, could still reach every rider on board straight by that rider's drop-off deadline (riders whose
  deadline is already out of reach from ``x_j`` do not count: nothing can save them); a drop-off ``(j, l)``
  is admissible when, after it, every other rider of ``j`` could still be reached in time the same way,
  unless no drop-off of ``j`` is (then all of ``j``'s drop-offs stay: they must be made);
- an inadmissible target gets the distance ``inf`` in ``d_vw`` / ``d_vo``: every step treats it as a
  target the vehicle cannot reach (departure 3 of docs/formulation.md): it is no candidate of ``H_k``,
  ``S_j``, the threshold rule, ``B_l`` or the ranks, so ``T_{k,j}`` holds only pickups its vehicle can
  make in time;
- ``pick_deadline`` makes a pickup that a simulated future route would reach late ineligible there
  (:func:`~rsopt.solvers.rhc.routes.future_route`): it contributes nothing to ``F``.

Without deadlines nothing of this runs and the tables are what they were.

A rider's promised drop-off (``RHCParams.promise_factor``; docs/formulation.md, "Promised drop-offs") is a
drop-off deadline of the same kind, ``ρ_i + promise_factor·τ_i``, applied by the same rule (the earlier of
the two when the service limits are on), except that a rider past its promise still binds: its vehicle
takes no new pickup until it is dropped. It rejects nobody and sets no pickup deadline.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from rsopt.core.errors import InputError
from rsopt.core.model import Objective, PassengerView, StateView, Stop, StopKind, VehicleView
from rsopt.core.network import Point, RoadNetwork
from rsopt.solvers.rhc.params import RHCParams

DROP, PICK = 0, 1  # target kinds; their order is the canonical key order (formulation.md, Conventions)

#: Seconds an arrival may pass a deadline and still count as in time: under half the engines' 1e-6 s
#: event grid, so that an arrival predicted within it is rounded onto the deadline, not past it.
DEADLINE_TOL_S = 1e-7

Target = tuple[int, int]  # (kind, row): a drop (onboard row) or a pick (waiting row)


# ============================================================================ distances between points
@dataclass(frozen=True, eq=False)
class Ends:
    """Where paths from and to a list of points leave and enter the junction graph."""

    exit_node: np.ndarray
    pre: np.ndarray
    entry_node: np.ndarray
    post: np.ndarray
    edge: np.ndarray
    offset: np.ndarray


def point_ends(net: RoadNetwork, pts: Sequence[Point]) -> Ends:
    """:class:`Ends` of a list of points."""
    if not len(pts):
        return ends_of(net, np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    node, edge, off = zip(*pts, strict=True)
    return ends_of(net, np.array(node, dtype=np.int64), np.array(edge, dtype=np.int64),
                   np.array(off, dtype=np.float64))


def ends_of(net: RoadNetwork, node: np.ndarray, edge: np.ndarray, off: np.ndarray) -> Ends:
    """:class:`Ends` of points given as arrays (junction, edge, offset)."""
    n = len(node)
    on_edge = edge >= 0
    e = np.where(on_edge, edge, 0)
    length = net.edge_length[e] if n else np.zeros(0)
    return Ends(
        exit_node=np.where(on_edge, net.edge_to[e] if n else e, node),
        pre=np.where(on_edge, length - off, 0.0),
        entry_node=np.where(on_edge, net.edge_from[e] if n else e, node),
        post=np.where(on_edge, off, 0.0),
        edge=edge,
        offset=off,
    )


def sub_ends(e: Ends, idx: np.ndarray) -> Ends:
    """The rows ``idx`` of ``e``."""
    return Ends(e.exit_node[idx], e.pre[idx], e.entry_node[idx], e.post[idx], e.edge[idx], e.offset[idx])


def dist_matrix(net: RoadNetwork, a: Ends, b: Ends) -> np.ndarray:
    """``d(x, y)`` for every ``x`` of ``a`` and ``y`` of ``b`` (no U-turns mid-edge)."""
    out = a.pre[:, None] + net.dist[a.exit_node[:, None], b.entry_node[None, :]] + b.post[None, :]
    same = (a.edge[:, None] >= 0) & (a.edge[:, None] == b.edge[None, :])
    if same.any():
        gap = b.offset[None, :] - a.offset[:, None]
        out = np.where(same & (gap >= 0), gap, out)
    return out


def dist_pairs(net: RoadNetwork, a: Ends, b: Ends) -> np.ndarray:
    """``d(x_k, y_k)`` elementwise for two equally long lists of points."""
    out = a.pre + net.dist[a.exit_node, b.entry_node] + b.post
    gap = b.offset - a.offset
    return np.where((a.edge >= 0) & (a.edge == b.edge) & (gap >= 0), gap, out)


def pair_distances(net: RoadNetwork, xs: Sequence[Point], ys: Sequence[Point]) -> np.ndarray:
    """``d(xs[k], ys[k])`` for every ``k``, vectorized (the diagonal of ``distance_matrix``)."""
    if len(xs) != len(ys):
        raise ValueError("pair_distances needs two lists of equal length")
    return dist_pairs(net, point_ends(net, xs), point_ends(net, ys))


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
    ends_v: Ends
    ends_w: Ends
    ends_o: Ends
    # service guarantees (module docstring): whether they apply, and the waiting rows' pickup deadlines
    deadlines: bool = False
    pick_deadline: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (W,); empty without deadlines
    rejected: tuple[int, ...] = ()  # waiting ids left out: no vehicle can reach them by their pickup deadline
    # ``veh_target`` as arrays: the stop kind and passenger of every vehicle's current target, -1 for none
    target_kind: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    target_pid: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    # the times the rewards count from (``RHCParams.reward_from_now``): ``phi`` and ``rho``, or ``t`` for all
    phi_r: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rho_r: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_vehicles(self) -> int:
        return len(self.veh_id)

    @property
    def n_waiting(self) -> int:
        return len(self.wait_id)

    # ------------------------------------------------------------------ target helpers
    def stop(self, g: Target) -> Stop:
        kind, row = g
        return Stop.drop(int(self.onb_id[row])) if kind == DROP else Stop.pick(int(self.wait_id[row]))

    def key(self, g: Target) -> tuple[int, int]:
        """The canonical key (docs/formulation.md, Conventions): drops ``(0, i)`` before picks ``(1, i)``."""
        kind, row = g
        return (kind, int(self.onb_id[row]) if kind == DROP else int(self.wait_id[row]))

    def target_of(self, k: int, stop: Stop) -> Target:
        """The (kind, row) of ``stop`` as a target of vehicle index ``k``."""
        i = int(stop.passenger)
        if stop.kind is StopKind.PICK:
            if i not in self.wait_row:
                raise InputError(f"pick {i}: passenger {i} is not waiting")
            return (PICK, self.wait_row[i])
        row = self.onb_row.get(i, -1)
        if row < 0 or int(self.onb_veh[row]) != k:
            raise InputError(f"drop {i}: passenger {i} is not on board vehicle {int(self.veh_id[k])}")
        return (DROP, row)

    def onboard_rows(self, k: int) -> range:
        s = int(self.onb_start[k])
        return range(s, s + int(self.load[k]))

    def dist_from_vehicle(self, k: int, g: Target) -> float:
        kind, row = g
        return float(self.d_vo[row]) if kind == DROP else float(self.d_vw[k, row])

    def dist_between(self, a: Target, b: Target) -> float:
        """``d(c_a, c_b)`` between two target points (drops of one vehicle only)."""
        (ka, ra), (kb, rb) = a, b
        if ka == PICK:
            return float(self.d_ww[ra, rb]) if kb == PICK else float(self.d_wo[ra, rb])
        if kb == PICK:
            return float(self.d_ow[ra, rb])
        return float(self.d_oo[ra, rb - int(self.onb_start[self.onb_veh[ra]])])

    def feasible(self, k: int) -> list[Target]:
        """``Φ_j`` (eq. 11): own drops, and every waiting pickup if the vehicle can pick."""
        out: list[Target] = [(DROP, o) for o in self.onboard_rows(k)]
        if self.can_pick[k]:
            out.extend((PICK, w) for w in range(self.n_waiting))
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
        """``rew(g, τ)``: ``μ_w(T − (τ − φ))`` for a pickup, ``μ_y(T − (τ − ρ))`` for a drop-off (``t_k`` for
        ``φ`` and ``ρ`` with ``reward_from_now``: ``phi_r``, ``rho_r``)."""
        kind, row = g
        if kind == PICK:
            return self.mu_w * (self.T - (tau - float(self.phi_r[row])))
        return self.mu_y * (self.T - (tau - float(self.rho_r[row])))


# ============================================================================ the fleet's rows
class FleetTable:
    """The per-vehicle rows of :func:`make_context` (ascending vehicle id), kept from epoch to epoch.

    :meth:`update` re-reads only the vehicles whose :class:`~rsopt.core.model.VehicleView` is not the
    very object read last time (the engines hand the same object for a vehicle that did not change:
    ``rsopt.engines.builtin``), and all of them when the set of vehicles changed. A view is immutable,
    so a row read from the same object is the row a fresh read gives: the tables are the same with or
    without the cache (``tests/test_city_speed_equivalence.py``).
    """

    def __init__(self) -> None:
        self.vids: list[int] = []
        self.views: list[VehicleView] = []
        self.load = np.zeros(0, np.int64)
        self.cap = np.zeros(0, np.int64)
        self.speed = np.zeros(0, np.float64)
        self.leaving = np.zeros(0, bool)
        self.n_onb = np.zeros(0, np.int64)
        self.node = np.zeros(0, np.int64)
        self.edge = np.zeros(0, np.int64)
        self.offset = np.zeros(0, np.float64)
        self.target_kind = np.zeros(0, np.int64)
        self.target_pid = np.zeros(0, np.int64)
        self.pos: list[Point] = []
        self.riders: list[list[int]] = []  # each vehicle's riders, ascending ids
        self.target: list[Stop | None] = []

    def update(self, state: StateView) -> FleetTable:
        """Bring the rows to ``state``'s vehicles; returns ``self``."""
        vids = sorted(state.vehicles)
        views = list(map(state.vehicles.__getitem__, vids))
        if vids != self.vids:
            self._resize(vids)
            changed: Sequence[int] = range(len(vids))
        else:
            changed = [k for k, (v, w) in enumerate(zip(views, self.views, strict=True)) if v is not w]
        if len(changed):
            rows = [views[k] for k in changed]
            idx = np.fromiter(changed, np.int64, len(changed))
            targets = [v.plan[0] if v.plan else None for v in rows]
            cols = list(zip(*[(v.load, v.capacity, v.speed, v.leaving, len(v.onboard), *v.position,
                               -1 if u is None else u[0], -1 if u is None else u[1])
                              for v, u in zip(rows, targets, strict=True)], strict=True))
            for arr, col in zip((self.load, self.cap, self.speed, self.leaving, self.n_onb, self.node, self.edge,
                                 self.offset, self.target_kind, self.target_pid), cols, strict=True):
                arr[idx] = np.array(col, dtype=arr.dtype)
            for k, v, u in zip(changed, rows, targets, strict=True):
                self.pos[k] = v.position
                self.riders[k] = [int(i) for i in sorted(v.onboard)]
                self.target[k] = u
        self.views = views
        return self

    def _resize(self, vids: list[int]) -> None:
        a = len(vids)
        self.vids = vids
        self.views = []
        self.load, self.cap, self.n_onb = (np.zeros(a, np.int64) for _ in range(3))
        self.node, self.edge, self.target_kind, self.target_pid = (np.zeros(a, np.int64) for _ in range(4))
        self.speed, self.offset = np.zeros(a, np.float64), np.zeros(a, np.float64)
        self.leaving = np.zeros(a, bool)
        self.pos = [Point(-1, -1, 0.0)] * a
        self.riders = [[] for _ in range(a)]
        self.target = [None] * a


def make_context(state: StateView, params: RHCParams, objective: Objective, *, deadlines: bool = False,
                 cache: FleetTable | None = None) -> Context:
    """Tabulate the state at ``t_k``: positions, loads, passengers and all distances the steps read.

    With ``deadlines`` (the run's service limits are active) the passengers' deadlines restrict the
    tables as the module docstring says; without, they are ignored. ``cache``, a :class:`FleetTable`
    kept from epoch to epoch by the caller, re-reads only the vehicles whose view changed; the context
    is the same with or without it.
    """
    net = state.network
    t = float(state.time)
    fleet = (cache if cache is not None else FleetTable()).update(state)
    vids, a = fleet.vids, len(fleet.vids)
    load, cap, speed, leaving = fleet.load.copy(), fleet.cap.copy(), fleet.speed.copy(), fleet.leaving.copy()
    if a and not (np.all(np.isfinite(speed)) and speed.min() > 0):
        raise InputError("RHC state: every vehicle speed must be finite and > 0")
    bad = np.flatnonzero((fleet.n_onb != load) | (load > cap))
    if len(bad):
        k = int(bad[0])
        raise InputError(f"RHC state: vehicle {vids[k]} has load {load[k]} but {fleet.n_onb[k]} on board")
    can_pick = (load < cap) & ~leaving
    veh_pos: tuple[Point, ...] = tuple(fleet.pos)

    onb_veh = np.repeat(np.arange(a, dtype=np.int64), load)  # rows by (vehicle index, id)
    onb_ids = list(itertools.chain.from_iterable(fleet.riders))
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

    ev = ends_of(net, fleet.node.copy(), fleet.edge.copy(), fleet.offset.copy())
    eo = point_ends(net, odest)
    if len(onb_ids):
        d_vo = dist_pairs(net, sub_ends(ev, onb_veh), eo)
    else:
        d_vo = np.zeros(0)

    wids = sorted(state.waiting)
    wait = [state.waiting[i] for i in wids]
    worig = tuple(p.origin for p in wait)
    ew = point_ends(net, worig)
    d_vw = dist_matrix(net, ev, ew)
    rejected: tuple[int, ...] = ()
    pick_deadline = np.zeros(0)
    if deadlines:
        pick_deadline = np.array([p.pickup_deadline for p in wait], dtype=np.float64)
        d_ow_all = dist_matrix(net, eo, ew)
        keep = _reachable_in_time(t, d_vw, d_vo, d_ow_all, speed, load, cap, leaving, onb_veh, pick_deadline)
        if not keep.all():
            kept = np.flatnonzero(keep)
            rejected = tuple(int(wids[w]) for w in np.flatnonzero(~keep))
            wids, wait, worig = [wids[w] for w in kept], [wait[w] for w in kept], tuple(worig[w] for w in kept)
            ew, d_vw, pick_deadline = sub_ends(ew, kept), d_vw[:, kept], pick_deadline[kept]
    phi = np.array([p.request_time for p in wait], dtype=np.float64)
    d_ww = dist_matrix(net, ew, ew)
    d_wo = dist_matrix(net, ew, eo)
    d_ow = dist_matrix(net, eo, ew)
    cmax = int(load.max()) if a else 0
    d_oo = np.full((len(onb_ids), cmax), np.inf)
    if len(onb_ids) and cmax:
        counts = load[onb_veh]
        rows = np.repeat(np.arange(len(onb_ids)), counts)
        local = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)  # 0..load-1 per row
        cols = onb_start[onb_veh[rows]] + local
        d_oo[rows, local] = dist_pairs(net, sub_ends(eo, rows), sub_ends(eo, cols))
    promise = params.promise_factor
    if (deadlines or promise is not None) and a:
        drop_deadline = (np.array([p.dropoff_deadline for p in passengers], dtype=np.float64)  # type: ignore[union-attr]
                         if deadlines else np.full(len(onb_ids), np.inf))
        if promise is not None and len(onb_ids):
            promised = rho + promise * direct_trip_s(net, passengers, eo, speed[onb_veh])
            drop_deadline = np.minimum(drop_deadline, promised)
        picks = pick_deadline if deadlines else np.full(len(wids), np.inf)
        d_vw, d_vo = _mask_untimely(t, d_vw, d_vo, d_wo, d_oo, speed, load, onb_start, onb_veh, picks, drop_deadline,
                                    bind_lost=promise is not None)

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
        can_pick=can_pick, veh_target=tuple(fleet.target), onb_start=onb_start,
        wait_id=np.array(wids, dtype=np.int64), wait_origin=worig, phi=phi,
        onb_id=onb_id, onb_veh=onb_veh, onb_dest=tuple(odest), rho=rho,
        d_vw=d_vw, d_vo=d_vo, d_ww=d_ww, d_wo=d_wo, d_ow=d_ow, d_oo=d_oo, nb_w=nb_w, nb_o=nb_o,
        wait_row=dict(zip(map(int, wids), range(len(wids)), strict=True)),
        onb_row=dict(zip(onb_ids, range(len(onb_ids)), strict=True)),
        ride_cost=ride_cost, ends_v=ev, ends_w=ew, ends_o=eo,
        deadlines=deadlines, pick_deadline=pick_deadline, rejected=rejected,
        target_kind=fleet.target_kind.copy(), target_pid=fleet.target_pid.copy(),
        phi_r=np.full_like(phi, t) if params.reward_from_now else phi,
        rho_r=np.full_like(rho, t) if params.reward_from_now else rho,
    )


def _reachable_in_time(t: float, d_vw: np.ndarray, d_vo: np.ndarray, d_ow: np.ndarray, speed: np.ndarray,
                       load: np.ndarray, cap: np.ndarray, leaving: np.ndarray, onb_veh: np.ndarray,
                       pick_deadline: np.ndarray) -> np.ndarray:
    """Which waiting rows some vehicle in service can reach by their pickup deadline, in the best case.

    A vehicle with a free seat that is not leaving drives straight to ``o_i``; a full one that is not
    leaving first drops the rider whose destination makes the way to ``o_i`` shortest. With no vehicle
    in service nobody is rejected (one may join).
    """
    if len(speed) == 0:
        return np.ones(len(pick_deadline), dtype=bool)
    best = np.full(len(pick_deadline), np.inf)
    free = (load < cap) & ~leaving
    if free.any() and len(pick_deadline):
        best = np.min(t + d_vw[free] / speed[free][:, None], axis=0)
    full = (load >= cap) & ~leaving & (load > 0)
    rows = np.flatnonzero(full[onb_veh]) if len(onb_veh) else np.zeros(0, np.int64)
    if len(rows) and len(pick_deadline):
        v = speed[onb_veh[rows]][:, None]
        via = (t + d_vo[rows][:, None] / v) + d_ow[rows] / v
        best = np.minimum(best, via.min(axis=0))
    return best <= pick_deadline + DEADLINE_TOL_S


def _mask_untimely(t: float, d_vw: np.ndarray, d_vo: np.ndarray, d_wo: np.ndarray, d_oo: np.ndarray,
                   speed: np.ndarray, load: np.ndarray, onb_start: np.ndarray, onb_veh: np.ndarray,
                   pick_deadline: np.ndarray, drop_deadline: np.ndarray,
                   bind_lost: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``d_vw`` and ``d_vo`` with ``inf`` for the targets that are not admissible (the module docstring).

    A rider whose deadline is out of reach already does not count, unless ``bind_lost`` (promised drop-offs):
    then it still binds, so a vehicle carrying a rider past its promise takes no new pickup, and drops that
    rider before the others unless that breaks another promise too (when no drop-off passes, all stay).
    """
    tau_w = t + d_vw / speed[:, None]  # (A, W): arrival at every origin
    bad_w = tau_w > pick_deadline[None, :] + DEADLINE_TOL_S
    o = len(onb_veh)
    if o:
        v_o = speed[onb_veh]
        tau_o = t + d_vo / v_o  # arrival at every rider's destination, straight
        savable = np.ones(o, dtype=bool) if bind_lost else tau_o <= drop_deadline + DEADLINE_TOL_S
        if len(pick_deadline):
            # After picking at o_w, a savable rider l must still be reachable straight by its deadline.
            late = savable[:, None] & (tau_w[onb_veh] + d_wo.T / v_o[:, None] > drop_deadline[:, None] + DEADLINE_TOL_S)
            has = np.flatnonzero(load > 0)
            bad_w[has] |= np.logical_or.reduceat(late, onb_start[has], axis=0)
        cmax = d_oo.shape[1]
        local = np.arange(cmax)[None, :]
        other = onb_start[onb_veh][:, None] + local  # the rows of the same vehicle's riders
        valid = (local < load[onb_veh][:, None]) & (other != np.arange(o)[:, None])
        other = np.where(valid, other, 0)
        late_o = valid & savable[other] & (tau_o[:, None] + d_oo / v_o[:, None]
                                           > drop_deadline[other] + DEADLINE_TOL_S)
        bad_o = late_o.any(axis=1) | ~np.isfinite(d_vo)
        # A vehicle keeps all its drop-offs when none is admissible: they must be made.
        some_good = np.bincount(onb_veh[~bad_o], minlength=len(speed)) > 0
        cut = bad_o & some_good[onb_veh]
        if cut.any():
            d_vo = np.where(cut, np.inf, d_vo)
    if bad_w.any():
        d_vw = np.where(bad_w, np.inf, d_vw)
    return d_vw, d_vo


def direct_trip_s(net: RoadNetwork, riders: Sequence[PassengerView | None], ends_dest: Ends,
                  speed: np.ndarray) -> np.ndarray:
    """Each rider's direct trip ``τ_i``, origin to destination on the controller's network at its vehicle's speed."""
    origins = point_ends(net, [p.origin for p in riders])  # type: ignore[union-attr]
    return np.asarray(dist_pairs(net, origins, ends_dest) / speed, dtype=np.float64)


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
