"""Sweep throughput: the same 64 runs on a Dask LocalCluster and in one serial loop, side by side.

Run:  python benchmarks/bench_sweep.py [--runs 64] [--workers 2] [--duration 20]

The runs are Experiment 1 (120 drones) shortened to ``--duration`` simulated seconds, seeds
0 … runs-1. Both sides start warm (``warm_up``, a tiny run that loads every compiled kernel:
in this process before the serial loop, on every worker right after the cluster starts); the
cluster's start-up and warm-up are reported separately.
Throughput = runs / wall seconds from the first task to the last stored row. Also shown: the
same runs in two plain warm processes without Dask (the machine's ceiling), and the CPU that
this process (client and in-process scheduler) used during the Dask run. Rows of both sides
are compared (timing columns aside) to show they are the same runs.
"""

from __future__ import annotations

import argparse
import json
import logging
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

from swarmshape.sweep import execute
from swarmshape.sweep import SweepPlan, execute_serial, parse_seeds
from swarmshape.sweep.rows import warm_up

TIMINGS = {"wall_time_s", "task_seconds", "solve_ms_mean", "solve_ms_max"}


def _rows(out):
    rows = {}
    for row in pq.read_table(Path(out) / "results.parquet").to_pylist():
        summary = json.loads(row.pop("summary_json"))
        summary.pop("wall_time_s"), summary.pop("assignment_solve_ms")
        rows[row["run_id"]] = (json.dumps(summary, sort_keys=True),
                               {k: v for k, v in row.items() if k not in TIMINGS and not (isinstance(v, float) and v != v)})
    return rows


PLAIN = """
import sys
from swarmshape.model import resolve_scenario
from swarmshape.sim.loop import simulate
from swarmshape.sweep.rows import warm_up
warm_up()
print("ready", flush=True)
sys.stdin.readline()
for seed in range(int(sys.argv[1]), int(sys.argv[2])):
    simulate(resolve_scenario("exp1", [f"duration_s={sys.argv[3]}", f"seed={seed}"]))
"""


def _two_plain_processes(runs, duration):
    """Wall seconds for the same runs split over two independent warm processes: the machine's ceiling."""
    half = runs // 2
    workers = [subprocess.Popen([sys.executable, "-c", PLAIN, str(a), str(b), str(duration)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True) for a, b in ((0, half), (half, runs))]
    for worker in workers:
        worker.stdout.readline()
    start = time.perf_counter()
    for worker in workers:
        worker.stdin.write("go\n")
        worker.stdin.flush()
    for worker in workers:
        worker.wait()
    return time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=64)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--duration", type=float, default=20.0)
    args = parser.parse_args(argv)
    from dask.distributed import Client, LocalCluster

    plan = SweepPlan("exp1", parse_seeds(f"0:{args.runs}"), (), (f"duration_s={args.duration}",))
    warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        execute_serial(plan, Path(tmp) / "serial")
        serial = time.perf_counter() - start
        start = time.perf_counter()
        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR)
        client = Client(cluster)
        client.run(warm_up)  # both sides start warm: this process ran warm_up() before its loop
        startup = time.perf_counter() - start
        try:
            cpu_before = resource.getrusage(resource.RUSAGE_SELF)
            start = time.perf_counter()
            execute(plan, Path(tmp) / "dask", client=client, progress=False)
            parallel = time.perf_counter() - start
            cpu_after = resource.getrusage(resource.RUSAGE_SELF)
        finally:
            client.close()
            cluster.close()
        same = _rows(Path(tmp) / "serial") == _rows(Path(tmp) / "dask")
        ceiling = _two_plain_processes(args.runs, args.duration)
    client_cpu = (cpu_after.ru_utime - cpu_before.ru_utime) + (cpu_after.ru_stime - cpu_before.ru_stime)
    print(f"{args.runs} runs of Experiment 1 shortened to {args.duration:g} s")
    print(f"{'side':<26} {'wall s':>8} {'runs / s':>9} {'x serial':>9}")
    print(f"{'serial loop (1 process)':<26} {serial:8.2f} {args.runs / serial:9.2f} {1.0:9.2f}")
    print(f"{f'LocalCluster, {args.workers} workers':<26} {parallel:8.2f} {args.runs / parallel:9.2f} {serial / parallel:9.2f}")
    print(f"{'2 plain processes (no Dask)':<26} {ceiling:8.2f} {args.runs / ceiling:9.2f} {serial / ceiling:9.2f}")
    print(f"client and in-process scheduler CPU during the Dask run: {client_cpu:.2f} s "
          f"({100 * client_cpu / parallel:.0f} % of one core)")
    print(f"cluster start-up and warm-up (not in the throughput): {startup:.2f} s; "
          f"with it: {serial / (parallel + startup):.2f}x; rows identical: {same}")


if __name__ == "__main__":
    main()
