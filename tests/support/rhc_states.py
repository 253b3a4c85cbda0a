"""Random small states for the RHC builder, and the hypothesis cases of its property tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from rsopt.core.model import Objective, PassengerView, Plan, StateView, Stop, VehicleView
from rsopt.core.network import RoadNetwork, grid_network
from rsopt.solvers.rhc import RHCParams
from tests.support.networks import quarter_point


def rhc_state(rng: np.random.Generator, net: RoadNetwork, n_veh: int, n_wait: int, *, t: float = 30.0,
              plans: bool = False) -> StateView:
    """A random state for the RHC builder: loads, passengers on board and waiting, at integer times.

    With ``plans``, a vehicle may have a current target (a drop on board or a waiting pick) and a
    leave request; without, every vehicle is IDLE and in service.
    """
    vehicles: dict[int, VehicleView] = {}
    onboard: dict[int, PassengerView] = {}
    pid = 0
    for j in range(n_veh):
        cap = int(rng.integers(1, 5))
        load = int(rng.integers(0, cap + 1))
        ids = tuple(range(pid, pid + load))
        for i in ids:
            rho = t - float(rng.integers(0, 20))
            onboard[i] = PassengerView(i, rho - float(rng.integers(0, 10)), quarter_point(net, rng),
                                       quarter_point(net, rng), j, rho)
        pid += load
        speed = float(rng.choice([0.5, 1.0, 2.0]))
        vehicles[j] = VehicleView(j, quarter_point(net, rng), load, cap, speed, ids, ())
    waiting = {i: PassengerView(i, t - float(rng.integers(0, 20)), quarter_point(net, rng), None)
               for i in range(pid, pid + n_wait)}
    if plans:
        for j, v in vehicles.items():
            u = rng.random()
            plan: Plan = ()
            if u < 0.35 and v.onboard:
                plan = (Stop.drop(int(rng.choice(v.onboard))),)
            elif u < 0.7 and waiting:
                plan = (Stop.pick(int(rng.choice(list(waiting)))),)
            vehicles[j] = v._replace(plan=plan, leaving=bool(rng.random() < 0.1))
    return StateView(t, net, vehicles, waiting, dict(sorted(onboard.items())))


T_HORIZON = 100.0


# ---------------------------------------------------------------------------------------- random states
def random_state(seed: int, side: tuple[int, int], n_veh: int, n_wait: int) -> StateView:
    rng = np.random.default_rng(seed)
    net = grid_network(side[0], side[1], float(rng.choice([1.0, 2.0])))
    return rhc_state(rng, net, n_veh, n_wait)


cases = st.fixed_dictionaries({
    "seed": st.integers(0, 2**31),
    "side": st.sampled_from([(3, 3), (3, 4), (4, 4)]),
    "n_veh": st.integers(2, 4),
    "n_wait": st.integers(2, 6),
    "omega": st.sampled_from([0.05, 0.5, 0.95]),
    "b": st.sampled_from([2, 3]),
    "discount": st.sampled_from(["none", "exp"]),
    "mu": st.sampled_from([0.25, 0.5, 0.75]),
    "D": st.sampled_from([5.0, 10.0]),
})


def case_setup(case: dict) -> tuple[StateView, RHCParams, Objective]:
    state = random_state(case["seed"], case["side"], case["n_veh"], case["n_wait"])
    params = RHCParams(mu=case["mu"], D_m=case["D"], b=case["b"], discount=case["discount"], lexmin=True)
    obj = Objective(omega=case["omega"], w_max=10.0, y_max=10.0, horizon_T=T_HORIZON)
    return state, params, obj
