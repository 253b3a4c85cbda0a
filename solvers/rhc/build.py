"""The one entry to the build of the per-event subproblem: the fast array build, or the reference when asked."""

from __future__ import annotations

from rsopt.core.model import Objective, StateView
from rsopt.solvers.rhc.context import Context, make_context
from rsopt.solvers.rhc.fast import build_fast
from rsopt.solvers.rhc.info import BuildInfo
from rsopt.solvers.rhc.params import RHCParams
from rsopt.solvers.rhc.reference import build_reference
from rsopt.solvers.subproblem import Subproblem


def build_subproblem(
    state: StateView,
    params: RHCParams,
    objective: Objective,
    *,
    ctx: Context | None = None,
    reference: bool = False,
    deadlines: bool = False,
) -> tuple[Subproblem, BuildInfo]:
    """Algorithm 1, steps 1-4: the subproblem of the full solve at ``state.time`` (docs/formulation.md, steps 1-4).

    By default the vectorized fast path (:func:`~rsopt.solvers.rhc.fast.build_fast`) computes it;
    ``reference`` runs the straightforward steps (:func:`~rsopt.solvers.rhc.reference.build_reference`)
    instead. The equivalence tests compare the two: the same subproblem, bit for bit.

    Parameters
    ----------
    ctx
        The state's tables, when the caller has made them already (:func:`~rsopt.solvers.rhc.context.make_context`).
    deadlines
        Plan to the passengers' deadlines (the run's service limits are active): the targets are
        restricted where the tables are made (:mod:`rsopt.solvers.rhc.context`); ignored with ``ctx``.

    Returns
    -------
    The :class:`~rsopt.solvers.subproblem.Subproblem` (pairs in canonical order) and a :class:`BuildInfo`
    with ``H_k``, the sets ``Φ_j``, ``F_j``, ``S_j``, ``T_{k,j}`` and every pair's simulated future route.
    """
    ctx = make_context(state, params, objective, deadlines=deadlines) if ctx is None else ctx
    return build_reference(ctx, params) if reference else build_fast(ctx, params)
