"""The registered subproblem solvers, the check that they reach one optimum, and the check that the RHC
subproblem's fast build equals its reference build."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from rsopt.core.model import Objective, StateView
from rsopt.solvers.registry import load_solvers
from rsopt.solvers.rhc import RHCParams
from rsopt.solvers.rhc.build import build_subproblem
from rsopt.solvers.rhc.info import BuildInfo
from rsopt.solvers.subproblem import Subproblem

#: Every registered solver, built once: ``enum``, ``milp``, ``fast``.
SOLVERS = {name: factory() for name, factory in load_solvers().items()}


def assert_same_optimum(sp: Subproblem) -> None:
    """Every solver's lexicographic-minimum optimum of ``sp`` has the enumeration's value and choice."""
    sols = {name: s.solve(sp, lexmin=True) for name, s in SOLVERS.items()}
    ref = sols["enum"]
    for name, sol in sols.items():
        assert sol.value == pytest.approx(ref.value, rel=1e-7, abs=1e-9), name
        assert np.array_equal(sol.choice, ref.choice), name


def fast_build_equals_reference(state: StateView, params: RHCParams, objective: Objective,
                                **kw: Any) -> tuple[Subproblem, BuildInfo]:
    """Build ``state``'s subproblem both ways (``kw``: e.g. ``deadlines``), assert them equal bit for bit (the
    coefficient arrays, the active sets, future sets and routes), and return the fast one with its info."""
    sp_r, info_r = build_subproblem(state, params, objective, reference=True, **kw)
    sp_f, info_f = build_subproblem(state, params, objective, **kw)
    for field in ("vehicles", "pair_vehicle", "pair_kind", "pair_passenger", "r", "F", "tau", "idle"):
        assert getattr(sp_f, field).tobytes() == getattr(sp_r, field).tobytes(), field
    assert info_f.active == info_r.active and info_f.future == info_r.future and info_f.routes == info_r.routes
    return sp_f, info_f
