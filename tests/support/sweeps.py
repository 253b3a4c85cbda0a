"""Tables of a sweep's runs: the outcome columns of a run table, and made-up runs of the paper's grid."""

from __future__ import annotations

import pandas as pd

from rsopt.experiment.reproduce import FLEETS, OMEGAS, SWEEPS, VERSUS, _setting_key, settings
from rsopt.experiment.store import WALL_COLUMNS


def outcome(runs: pd.DataFrame) -> pd.DataFrame:
    """The run table without its wall-clock columns, in a fixed order."""
    return runs.drop(columns=WALL_COLUMNS).sort_values("key").reset_index(drop=True)


def fake_runs(rhc_ws: float, gh_ws: float, occ_up: bool) -> pd.DataFrame:
    st = settings(False)
    rows = []
    for seed in (1, 2, 3):
        jitter = 1 + 0.01 * seed
        for name in SWEEPS.values():
            for k, w in enumerate(OMEGAS):
                occ = 1.0 + k if occ_up else 3.0 - k
                rows.append(dict(setting=_setting_key(st[name], w), variant="rhc", seed=seed, status="ok",
                                 weighted_sum=rhc_ws * jitter, occupancy=occ, mean_travel_min=5.0 + k,
                                 mean_wait_min=5.0))
        for name in VERSUS.values():
            for m, ws in (("rhc", rhc_ws), ("gh", gh_ws)):
                rows.append(dict(setting=_setting_key(st[name], 0.5), variant=m, seed=seed, status="ok",
                                 weighted_sum=ws * jitter, occupancy=2.0, mean_travel_min=5.0, mean_wait_min=5.0))
        for few, many in FLEETS.values():
            for name, ws in ((few, 0.2), (many, 0.1)):
                rows.append(dict(setting=_setting_key(st[name], 0.5), variant="rhc", seed=seed, status="ok",
                                 weighted_sum=ws * jitter, occupancy=2.0, mean_travel_min=5.0, mean_wait_min=5.0))
    runs = pd.DataFrame(rows).drop_duplicates(["setting", "variant", "seed"])
    return runs.assign(wall_s=1.0, decision_ms_median=1.0, decision_ms_p95=2.0)
