"""The event-driven RHC controller of Chen & Cassandras (paper §IV; docs/formulation.md), by the steps of Algorithm 1.

Every step is a function of a :class:`~rsopt.solvers.rhc.context.Context` (the state at ``t_k`` as arrays,
with its distance tables and the parameters), so each can be tested on its own. The modules:

- :mod:`~rsopt.solvers.rhc.params`: :class:`RHCParams` and the presets :data:`CHOSEN`, :data:`PAPER`;
- :mod:`~rsopt.solvers.rhc.context`: the state at ``t_k`` as arrays and its distance tables;
- :mod:`~rsopt.solvers.rhc.horizon`: step 1 and 2a, ``H_k`` and the horizon points ``F_j``;
- :mod:`~rsopt.solvers.rhc.values`: step 2b and 4, the travel values ``V``, ``V̄``, rewards, the discount;
- :mod:`~rsopt.solvers.rhc.active`: step 2c, the active target sets ``S_j``;
- :mod:`~rsopt.solvers.rhc.routes`: step 3, priority ranks, the future sets ``T_{k,j}`` and routes, ``F``;
- :mod:`~rsopt.solvers.rhc.threshold`: the threshold rule for new requests (eq. 28);
- :mod:`~rsopt.solvers.rhc.reference` and :mod:`~rsopt.solvers.rhc.fast`: the two builds of the subproblem (the
  straightforward one and the array one, equal bit for bit), both on the step modules;
  :mod:`~rsopt.solvers.rhc.build` chooses between them; :mod:`~rsopt.solvers.rhc.info` is what a build found;
- :mod:`~rsopt.solvers.rhc.policy`: :class:`RHCPolicy` and the ``make_rhc*`` factories the methods name.
"""

from rsopt.solvers.rhc.params import CHOSEN, PAPER, PRESETS, RHCParams, preset
from rsopt.solvers.rhc.policy import (
    RHCPolicy,
    make_rhc,
    make_rhc_enum,
    make_rhc_milp,
    make_rhc_paper,
    make_rhc_paper_enum,
    make_rhc_paper_milp,
)

__all__ = [
    "CHOSEN",
    "PAPER",
    "PRESETS",
    "RHCParams",
    "RHCPolicy",
    "make_rhc",
    "make_rhc_enum",
    "make_rhc_milp",
    "make_rhc_paper",
    "make_rhc_paper_enum",
    "make_rhc_paper_milp",
    "preset",
]
