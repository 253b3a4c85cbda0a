"""Where a sweep's runs are executed: in this process, a local process pool, or a Dask cluster.

:func:`execute` runs one spec and returns its record (:mod:`rsopt.experiment.store`); the results do not
depend on where it ran, wall-time columns aside. The pool and Dask executors hand each record to a
``done`` callback in the process that started the sweep, which saves it.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager, nullcontext
from multiprocessing.context import BaseContext
from typing import Any

from rsopt.core.errors import InputError, RunStopped
from rsopt.core.metrics import passenger_table, summarize
from rsopt.core.model import Objective
from rsopt.core.records import EndKind, EndReason
from rsopt.engines.base import load_engine, stop_rule
from rsopt.experiment.progress import SweepProgress
from rsopt.experiment.runner import run_parameters, run_policy
from rsopt.experiment.spec import RunSpec
from rsopt.experiment.store import failed_record, run_record

#: Seconds past a run's wall-time limit at which the alarm stops a run stuck inside one decision.
ALARM_MARGIN_S = 60.0
#: A wall-time limit longer than this (about three years) is no limit: no alarm is armed for it.
MAX_ALARM_S = 1e8


class _Deadline:
    """A run monitor: stops the run past its wall-time limit, reports progress now and then."""

    def __init__(self, limit_s: float | None, report: Callable[[float, int], None] | None = None) -> None:
        self.limit_s = limit_s
        self.stop_at = time.monotonic() + limit_s if limit_s else math.inf
        self.report = report
        self._next = 0.0

    def __call__(self, t: float, measured: int) -> None:
        now = time.monotonic()
        if now > self.stop_at:
            raise RunStopped(f"wall-time limit of {self.limit_s:g} s")
        if self.report is not None and now >= self._next:
            self._next = now + 0.5
            self.report(t, measured)


@contextmanager
def run_alarm(run_timeout: float | None) -> Iterator[None]:
    """Stop a run stuck inside one decision: :class:`RunStopped` by SIGALRM, :data:`ALARM_MARGIN_S` past the limit.

    The monitor looks at the clock only between events, so a decision that never returns needs a
    signal. A SIGALRM handler is process-wide: only the owner of the process arms it. The pool's
    workers are processes the executor started, so :func:`_pool_execute` always does; in the sweep's
    own process it is the caller's choice (``execute(..., alarm=True)``; ``rsopt compare`` makes it).
    Signals reach the main thread only: elsewhere (a Dask worker's thread) this does nothing.
    """
    if (not run_timeout or not run_timeout + ALARM_MARGIN_S < MAX_ALARM_S
            or threading.current_thread() is not threading.main_thread() or not hasattr(signal, "SIGALRM")):
        yield  # no limit worth a timer (``inf``, ``1e300``: setitimer cannot hold them), or no signals here
        return

    def _fire(signum: int, frame: Any) -> None:
        raise RunStopped(f"wall-time limit of {run_timeout:g} s (stuck in one decision)")

    old = signal.signal(signal.SIGALRM, _fire)
    signal.setitimer(signal.ITIMER_REAL, float(run_timeout) + ALARM_MARGIN_S)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def execute(spec: RunSpec, run_timeout: float | None = None, report: Callable[[float, int], None] | None = None,
            *, alarm: bool = False) -> dict[str, Any]:
    """Run ``spec`` and return its record: the run-table row, the summary and the passengers as CSV.

    Never raises for a run that fails: its row says why (``status``), so that one run never stops a
    sweep. The wall-time limit stops the run and keeps what it simulated (``status`` says so);
    ``alarm`` also arms :func:`run_alarm` for a run stuck inside one decision. An interrupt
    (``KeyboardInterrupt``) that reaches the simulator ends the run as ``interrupted``
    (``end_kind``); elsewhere it propagates.
    """
    t0 = time.perf_counter()
    summary: dict[str, Any] | None = None
    passengers, reason, stop, error = None, None, None, None
    try:
        with run_alarm(run_timeout) if alarm else nullcontext():
            inst = spec.load_instance()  # a user's files: rebuilt here once per process, checked by content
            opts, objective = spec.options, Objective(omega=spec.omega)
            stop = stop_rule(inst, opts)
            result = run_policy(inst, spec.variant.make(), load_engine(opts.engine), seed=spec.seed,
                                objective=objective, opts=opts, stop=stop, monitor=_Deadline(run_timeout, report))
            passengers = passenger_table(result)
            summary = summarize(result, passengers)
            summary["parameters"] = run_parameters(result, instance=inst, method=spec.variant.label,
                                                   objective=objective, opts=opts)
            reason = result.end_reason
    except Exception as exc:  # noqa: BLE001 - a failed run is a row, not a crashed sweep
        passengers, summary, reason = None, None, None
        error = f"error: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    except RunStopped as stopped:  # the alarm fired outside the simulator's own loop
        passengers, summary, reason = None, None, None
        error = str(EndReason(EndKind.STOPPED, cause=stopped.reason))
    return run_record(spec, summary=summary, passengers=passengers, reason=reason, stop=stop, error=error,
                      wall=time.perf_counter() - t0)


def _worker_init(sweep_pid: int) -> None:
    """Pool workers die with the sweep and leave SIGINT to the sweep, which cancels them.

    A worker's parent is the fork server, not the sweep, and every worker holds the fork server's
    "parent alive" pipe open: once the sweep is gone (even by SIGKILL) neither would ever notice. So a
    worker watches the sweep's process itself and exits when it is gone; the fork server and the
    resource tracker then see their pipes close and end too.
    """
    # The executor started these processes: setting their signal dispositions is its business.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_watch, args=(sweep_pid,), name="rsopt-sweep-watch", daemon=True).start()


def _watch(pid: int, every_s: float = 1.0) -> None:
    while True:
        time.sleep(every_s)
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            os._exit(1)  # the sweep is gone: its records are what counts, this run is redone by a resume
        except PermissionError:  # the pid belongs to another user now: ours is gone
            os._exit(1)


def _pool_execute(spec: RunSpec, run_timeout: float | None) -> dict[str, Any]:
    return execute(spec, run_timeout, alarm=True)  # a worker is the pool's own process: see run_alarm


def run_pool(todo: Sequence[RunSpec], workers: int, run_timeout: float | None,
             done: Callable[[dict[str, Any]], None], progress: SweepProgress) -> None:
    """Execute ``todo`` on ``workers`` local processes; an interrupt ends the runs under way at once."""
    import multiprocessing as mp

    # Not "fork": a forked copy of a process that has run HiGHS inherits its thread pool without the
    # threads and spins forever. A fork server starts clean and preloads the code once.
    ctx: BaseContext
    if "forkserver" in mp.get_all_start_methods():
        server = mp.get_context("forkserver")
        server.set_forkserver_preload(["rsopt.experiment.executors", "rsopt.engines.builtin"])
        ctx = server
    else:
        ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))
    pending: dict[Future[dict[str, Any]], RunSpec] = {}
    queue = list(todo)
    try:
        while queue or pending:
            while queue and len(pending) < workers * 2:
                s = queue.pop(0)
                pending[pool.submit(_pool_execute, s, run_timeout)] = s
            finished, _ = wait(list(pending), timeout=1.0, return_when=FIRST_COMPLETED)
            for f in finished:
                s = pending.pop(f)
                try:
                    rec = f.result()
                except Exception as exc:  # noqa: BLE001 - a worker that died (memory, a signal) is a row
                    rec = failed_record(s, f"error: the worker died ({type(exc).__name__})")
                done(rec)
            if pending:
                progress.running(", ".join(f"{s.variant.label} {s.instance} s{s.seed}"
                                           for s in list(pending.values())[:workers]))
    finally:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        if pending:  # stopped early: end the runs under way at once (they are redone by --resume)
            for p in procs:
                p.terminate()


def connect_dask(scheduler: str) -> Any:
    """A client of the Dask cluster at ``scheduler`` (errors name the parameter ``scheduler``).

    dask.distributed is optional (``rsopt[cluster]``), so it is imported here, when a cluster is asked for.
    """
    try:
        from distributed import Client
    except ImportError:
        raise InputError("scheduler needs dask.distributed: pip install 'rsopt[cluster]'", param="scheduler") from None
    try:
        return Client(scheduler, timeout="20s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"scheduler {scheduler!r}: cannot reach the Dask scheduler ({exc})",
                         param="scheduler") from None


def run_dask(todo: Sequence[RunSpec], client: Any, run_timeout: float | None,
             done: Callable[[dict[str, Any]], None]) -> None:
    """Execute ``todo`` on the Dask cluster of ``client`` (:func:`connect_dask`); the caller closes it."""
    from distributed import as_completed

    futures = {client.submit(execute, s, run_timeout, key=f"rsopt-{s.key}", pure=False): s for s in todo}
    for f in as_completed(list(futures)):
        s = futures[f]
        try:
            rec = f.result()
        except Exception as exc:  # noqa: BLE001
            rec = failed_record(s, f"error: the Dask task failed ({type(exc).__name__}: {exc})")
        done(rec)
