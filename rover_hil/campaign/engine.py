"""A campaign on Dask: one task per run, rows written as they come back.

`open_cluster` gives a ``distributed.Client``: an embedded ``LocalCluster`` of N worker
processes with one thread each (a run is CPU-bound Python: one per core, and nothing in a
run polls or spins), or a running scheduler by address (``dask scheduler`` with ``dask
worker``s, dask-jobqueue, dask-kubernetes: anything a ``Client`` connects to). Dask does
the scheduling, queueing and retrying; a worker that dies has its runs done again
elsewhere (up to ``distributed.scheduler.allowed-failures`` times; after that the run is a
row with its error). `run_campaign` submits the runs not yet in the table, writes every
finished one to a part (`rover_hil.campaign.table`) and reports progress; a Ctrl-C writes
the finished runs, cancels the rest and closes the cluster.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from .execute import execute_run
from .metrics import TRUTH_METRICS
from .table import PartWriter

_LOST = "a worker died while running it"


class EngineError(RuntimeError):
    """The cluster cannot be reached or started; one sentence."""


@dataclass
class Progress:
    total: int
    done_before: int
    done: int = 0
    failing: int = 0
    errors: int = 0
    started: float = field(default_factory=time.monotonic)

    @property
    def rate_per_min(self) -> float:
        elapsed = time.monotonic() - self.started
        return 60.0 * self.done / elapsed if elapsed > 0 else 0.0

    @property
    def eta_s(self) -> float | None:
        rate = self.rate_per_min
        left = self.total - self.done_before - self.done
        return 60.0 * left / rate if rate > 0 else None

    def line(self) -> str:
        eta = self.eta_s
        eta_text = "—" if eta is None else f"{eta:.0f} s"
        return (f"{self.done_before + self.done}/{self.total} runs done, {self.failing} failing "
                f"so far ({self.errors} errors), {self.rate_per_min:.1f} runs/min, ETA {eta_text}")


@contextlib.contextmanager
def open_cluster(workers: int | None = None, scheduler: str | None = None):
    """A ``distributed.Client`` and the dashboard's address (None without one). A scheduler
    is waited for as long as Dask's ``distributed.comm.timeouts.connect`` (30 s; the
    environment's ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``)."""
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler,
                                timeout=dask.config.get("distributed.comm.timeouts.connect"))
            except (OSError, TimeoutError, ValueError) as exc:
                raise EngineError(f"cannot reach the Dask scheduler {scheduler}: "
                                  f"{exc or type(exc).__name__}") from None
            _check_workers(client, scheduler)
        else:
            cluster = LocalCluster(n_workers=workers or 1, threads_per_worker=1,
                                   processes=True, dashboard_address=":0",
                                   silence_logs=logging.ERROR,
                                   preload=["rover_hil.campaign.worker_setup"])
            client = Client(cluster)
    except BaseException:
        if cluster is not None:
            cluster.close()
        raise
    try:
        services = client.scheduler_info().get("services", {})
        yield client, (client.dashboard_link if "dashboard" in services else None)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _worker_version() -> str:
    from rover_hil import __version__

    return __version__


def _check_workers(client, scheduler: str) -> None:
    """`EngineError` unless every worker there is now runs this version of rover-hil."""
    from rover_hil import __version__

    try:
        versions = client.run(_worker_version)
    except Exception as exc:  # noqa: BLE001 - whatever a worker raised, in one sentence
        client.close()
        raise EngineError(f"a worker of {scheduler} cannot run rover-hil "
                          f"({type(exc).__name__}: {exc}): install it there") from None
    other = {worker: v for worker, v in versions.items() if v != __version__}
    if other:
        client.close()
        worker, version = next(iter(other.items()))
        raise EngineError(f"the worker {worker} runs rover-hil {version}, not {__version__}")


def run_campaign(client, runs, *, out_dir: Path, link: str, criteria, campaign_seed: int,
                 done_keys: set[str], logs_dir: str | None = None, on_progress=None,
                 progress_every_s: float = 1.0, writer: PartWriter | None = None) -> Progress:
    """Run every run of ``runs`` whose key is not in ``done_keys`` on ``client``; returns
    the progress at the end (or at a Ctrl-C, which propagates once the rows are written)."""
    from distributed import as_completed

    todo = [run for run in runs if run.key not in done_keys]
    progress = Progress(total=len(runs), done_before=len(runs) - len(todo))
    writer = writer or PartWriter(out_dir, written=done_keys)
    futures = {}
    try:
        for run in todo:
            future = client.submit(execute_run, run, link, criteria, campaign_seed, logs_dir,
                                   key=f"rover-hil-run-{link}-{run.key}", pure=False)
            futures[future.key] = (future, run)
        last_report = 0.0
        for future in as_completed([f for f, _ in futures.values()]):
            _, run = futures.pop(future.key)
            row = _row_of(future, run, link, criteria, campaign_seed)
            future.release()
            if writer.add(row):
                progress.done += 1
                progress.failing += not row["passed"]
                progress.errors += row["error"] is not None
            if on_progress is not None and time.monotonic() - last_report >= progress_every_s:
                on_progress(progress)
                last_report = time.monotonic()
    finally:
        writer.close()
        if futures:
            with contextlib.suppress(Exception):  # the cluster may be gone already
                client.cancel([f for f, _ in futures.values()])
    if on_progress is not None:
        on_progress(progress)
    return progress


def _row_of(future, run, link: str, criteria, campaign_seed: int) -> dict:
    """The run's row, or, for a run Dask gave up on, a row saying why."""
    if future.status == "finished":
        return future.result()
    exception = future.exception()
    name = type(exception).__name__
    why = _LOST if name == "KilledWorker" else f"{name}: {exception}"
    row = {"key": run.key, "seed": run.seed, "campaign_seed": campaign_seed,
           "replicate": run.replicate, "link": link, "controller": run.controller,
           **dict(run.point), **{m: float("nan") for m in TRUTH_METRICS}, "error": why,
           "stopped_by": "error", "passed": False}
    row.update({criterion.column: False for criterion in criteria})
    return row


__all__ = ["EngineError", "Progress", "open_cluster", "run_campaign"]
