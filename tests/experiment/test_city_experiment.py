"""The city-scale experiment (benchmarks/city/midtown-1000.toml): its settings, its first ones on a Dask cluster."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from rsopt.experiment.spec import Experiment
from rsopt.experiment.sweep import sweep
from rsopt.experiment.toml import load_experiment
from tests.support.paths import ROOT

CITY = ROOT / "benchmarks" / "city" / "midtown-1000.toml"


def test_the_experiment_is_the_star_around_1000_vehicles() -> None:
    """7 settings (base, fleets 500 and 2,000, 1 and 2 seats, waits 120 and 420 s) x 4 methods x 3 seeds."""
    exp = load_experiment(CITY)
    specs = exp.specs()
    assert len(specs) == 7 * 4 * 3
    points = sorted({(s.options.vehicles, s.options.capacity, s.options.max_wait_s) for s in specs})
    assert points == sorted([(1000, 4, 300), (500, 4, 300), (2000, 4, 300), (1000, 1, 300), (1000, 2, 300),
                             (1000, 4, 120), (1000, 4, 420)])
    assert {s.options.max_delay_s for s in specs} == {600}
    assert not set(exp.seeds) & set(range(300, 400))  # the seeds kept for independent checks


def _first_settings(exp: Experiment) -> Experiment:
    """The experiment's first two settings (the base, 500 vehicles), its cheapest method, a short clock."""
    short = replace(exp.options, warmup_s=60.0, window_s=60.0, drain_s=60.0)
    grid = tuple((k, v[:2] if k == "vehicles" else v[:1]) for k, v in exp.option_grid)
    return replace(exp, options=short, seeds=exp.seeds[:1], option_grid=grid,
                   variants=tuple(v for v in exp.variants if v.label == "nearest"))


@pytest.mark.cluster
def test_its_first_settings_run_on_a_local_dask_cluster(tmp_path: Path) -> None:
    """The experiment's runs go to a Dask LocalCluster unchanged and give the rows of one local worker."""
    distributed = pytest.importorskip("distributed")
    exp = _first_settings(load_experiment(CITY))
    assert [(s.options.vehicles, s.variant.label) for s in exp.specs()] == [(1000, "nearest"), (500, "nearest")]
    local, _ = sweep(exp, tmp_path / "local", workers=1, progress=False, figures=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        dask, _ = sweep(exp, tmp_path / "dask", scheduler=lc.scheduler_address, progress=False, figures=False)
    walls = [c for c in local.columns if "wall" in c or "_ms" in c]
    pd.testing.assert_frame_equal(local.drop(columns=walls), dask.drop(columns=walls))
    assert (tmp_path / "dask" / "passengers.csv").read_bytes() == (tmp_path / "local" / "passengers.csv").read_bytes()
    assert set(local["status"]) == {"ok"}


def test_the_slurm_starter_writes_a_job_script_without_a_slurm() -> None:
    """benchmarks/city/slurm_cluster.py builds its SLURMCluster (dask-jobqueue) and prints the job script."""
    pytest.importorskip("dask_jobqueue")
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "city" / "slurm_cluster.py"), "--queue", "normal",
                           "--account", "proj", "--activate", "source ~/rsopt/.venv/bin/activate",
                           "--print-job-script"], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert "#SBATCH -p normal" in lines and "#SBATCH -A proj" in lines and "#SBATCH --cpus-per-task=1" in lines
    assert "source ~/rsopt/.venv/bin/activate" in lines
    assert any("distributed.cli.dask_worker" in line and "--nthreads 1" in line for line in lines)
