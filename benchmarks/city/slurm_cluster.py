"""A Dask cluster on SLURM for ``rsopt compare --scheduler``, started with dask-jobqueue.

Run it on the cluster's login node, in the environment where rsopt is installed; it submits ``--jobs``
SLURM jobs, each one Dask worker of one core (a run is one process), prints the scheduler's address
and keeps the cluster up until Ctrl-C. In a second shell on the same node::

    python benchmarks/city/slurm_cluster.py --queue normal --account my-project --jobs 40
    rsopt compare --config benchmarks/city/midtown-1000.toml --out runs/city --scheduler tcp://10.1.2.3:8786

The sweep process writes every record as its run comes back, so ``--resume`` after a lost job or an
expired allocation redoes only the missing runs; the workers need no shared disk. ``--print-job-script``
prints the batch script a job would run and submits nothing.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--queue", required=True, help="the SLURM partition (#SBATCH -p)")
    p.add_argument("--account", default=None, help="the account charged (#SBATCH -A)")
    p.add_argument("--jobs", type=int, default=10, help="SLURM jobs, one worker of one core each (default 10)")
    p.add_argument("--memory", default="4GB", help="memory per job (default 4GB: a 2,000-vehicle run needs < 2)")
    p.add_argument("--walltime", default="04:00:00", help="time limit of each job (default 04:00:00)")
    p.add_argument("--activate", default=None,
                   help="a command each job runs first, e.g. 'source ~/rsopt/.venv/bin/activate'")
    p.add_argument("--print-job-script", action="store_true", help="print the job script, submit nothing")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error(f"--jobs {args.jobs}: at least one job is needed")
    try:
        from dask_jobqueue import SLURMCluster
    except ImportError:
        p.error("needs dask-jobqueue: pip install 'rsopt[cluster]'")
    cluster = SLURMCluster(
        queue=args.queue, account=args.account, cores=1, processes=1, memory=args.memory,
        walltime=args.walltime, job_script_prologue=[args.activate] if args.activate else [],
        scheduler_options={"dashboard_address": None},
    )
    try:
        if args.print_job_script:
            print(cluster.job_script())
            return 0
        cluster.scale(jobs=args.jobs)
        print(f"scheduler: {cluster.scheduler_address}  (rsopt compare ... --scheduler {cluster.scheduler_address})",
              flush=True)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        stop.wait()
        return 0
    finally:
        cluster.close()


if __name__ == "__main__":
    sys.exit(main())
