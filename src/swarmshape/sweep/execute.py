"""Run a sweep's missing runs on Dask distributed: a LocalCluster by default, or any scheduler.

Both go through the same code path (a ``distributed.Client``): tasks are the runs, each returns
its row (not trajectories), rows are stored as they arrive (:class:`~.store.RowStore`). Dask
re-runs a task whose worker died (up to ``retries`` times beyond the scheduler's own
``allowed-failures``); a run that fails is an error row. Before the first task every worker
loads the compiled solver (``rows.warm_up``), so compilation does not sit on the critical path.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

from swarmshape.sweep.plan import SweepPlan
from swarmshape.sweep.rows import run_row, warm_up
from swarmshape.sweep.store import RowStore

__all__ = ["SweepOutcome", "execute", "execute_serial"]


@dataclass(frozen=True)
class SweepOutcome:
    total: int  # runs in the plan
    skipped: int  # already stored before this call
    ran: list  # run ids computed by this call
    failed: int  # rows with an error among all of the plan's rows
    table_path: object  # OUT/results.parquet


def _progress(total, initial, enabled):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", desc="sweep")


def _finish(specs, store, skipped, ran):
    path, table = store.consolidate([spec.run_id for spec in specs])
    failed = 0 if table.num_rows == 0 else sum(e is not None for e in table.column("error").to_pylist())
    return SweepOutcome(len(specs), skipped, ran, failed, path)


def execute(plan: SweepPlan, out_dir, *, scheduler: str | None = None, workers: int | None = None,
            keep_runs: bool = False, progress: bool = True, retries: int = 2, client=None) -> SweepOutcome:
    """Run what ``out_dir`` does not hold yet; return how it went.

    Parameters
    ----------
    scheduler : str, optional — address of a running Dask scheduler (``tcp://host:port``);
        default: a LocalCluster with ``workers`` processes (default one per core), one thread each
    keep_runs : bool — also write each run's folder (summary.json, trajectories) to ``OUT/runs/``
        (the workers must see that folder: on another machine it is written there)
    client : distributed.Client, optional — use this client (left open) instead of making one
    """
    from dask.distributed import Client, LocalCluster, as_completed

    store = RowStore(out_dir)
    store.write_plan(plan)
    specs = plan.runs()
    done = store.done_ids()
    todo = [spec for spec in specs if spec.run_id not in done]
    skipped = len(specs) - len(todo)
    ran = []
    if not todo:
        return _finish(specs, store, skipped, ran)
    keep_dir = str((store.out / "runs").resolve()) if keep_runs else None
    cluster, own_client = None, client is None
    if own_client and scheduler is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    if own_client:
        client = Client(cluster if cluster is not None else scheduler)
    bar = _progress(len(specs), skipped, progress)
    try:
        client.run(warm_up)
        futures = client.map(run_row, todo, keep_runs_dir=keep_dir, key=[f"swarmshape-run-{s.run_id}" for s in todo],
                             retries=retries, pure=False)
        for future in as_completed(futures):
            row = future.result()
            store.write(row)
            ran.append(row["run_id"])
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    return _finish(specs, store, skipped, ran)


def execute_serial(plan: SweepPlan, out_dir, *, keep_runs: bool = False, progress: bool = False) -> SweepOutcome:
    """The same as :func:`execute` in this process, one run after another (reference and benchmark)."""
    store = RowStore(out_dir)
    store.write_plan(plan)
    specs = plan.runs()
    done = store.done_ids()
    todo = [spec for spec in specs if spec.run_id not in done]
    keep_dir = str((store.out / "runs").resolve()) if keep_runs else None
    bar = _progress(len(specs), len(specs) - len(todo), progress)
    ran = []
    for spec in todo:
        row = run_row(spec, keep_dir)
        store.write(row)
        ran.append(row["run_id"])
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return _finish(specs, store, len(specs) - len(todo), ran)
