"""The registered subproblem solvers, and the check that they reach one optimum."""

from __future__ import annotations

import numpy as np
import pytest

from rsopt.solvers.registry import load_solvers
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
