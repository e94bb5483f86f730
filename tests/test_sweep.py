"""Sweeps on Dask: same rows as serial runs and as `swarmshape run`, resume, error rows, bad input."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from swarmshape.cli import main
from swarmshape.model import resolve_scenario
from swarmshape.sim.loop import simulate
from swarmshape.sweep import execute
from swarmshape.sweep import SweepError, SweepPlan, execute_serial, parse_grid, parse_seeds, plan_from_file

SHORT = ("swarm.n_drones=10", "duration_s=1.5", "swarm.initial_spread_m=60.0")
TIMINGS = ("wall_time_s", "task_seconds", "solve_ms_mean", "solve_ms_max")


def _comparable(row):
    row = {k: ("nan" if isinstance(v, float) and v != v else v) for k, v in row.items() if k not in TIMINGS}
    summary = json.loads(row.pop("summary_json")) if row.get("summary_json") else None
    if summary is not None:
        summary.pop("wall_time_s"), summary.pop("assignment_solve_ms"), summary.pop("safety_filter_ms", None)
    return row, summary


def _rows(out):
    table = pq.read_table(out / "results.parquet")
    return {r["run_id"]: r for r in table.to_pylist()}


def test_seeds_and_grid_parsing():
    assert parse_seeds("0:5") == (0, 1, 2, 3, 4) and parse_seeds("3,7,9") == (3, 7, 9)
    assert parse_seeds("10:20:5") == (10, 15)
    for bad in ("", "a:b", "5:1", "1,1", "-1,2", "1:2:3:4"):
        with pytest.raises(SweepError):
            parse_seeds(bad)
    grid = parse_grid(["control.law=paper,braking", "wind.constant_mps2=[1.0, 0, 0],[0, 1.0, 0]"])
    assert grid == (("control.law", ("paper", "braking")), ("wind.constant_mps2", ("[1.0, 0, 0]", "[0, 1.0, 0]")))
    for bad in (["control.law"], ["control.law=paper,"], ["a=1", "a=2"], ["seed=1,2"], ["x=1,1"]):
        with pytest.raises(SweepError):
            parse_grid(bad)


def test_sweep_file_says_the_same(tmp_path):
    study = tmp_path / "study.toml"
    study.write_text('scenario = "exp1"\nseeds = [4, 5]\nset = ["duration_s=1.0"]\n'
                     '[grid]\n"control.law" = ["paper", "braking"]\n"vehicle.max_accel_mps2" = [50.0, 100.0]\n')
    plan = plan_from_file(study)
    assert plan.seeds == (4, 5) and plan.overrides == ("duration_s=1.0",)
    assert dict(plan.grid) == {"control.law": ("paper", "braking"), "vehicle.max_accel_mps2": ("50.0", "100.0")}
    runs = plan.runs()
    assert len(runs) == 8 and len({r.run_id for r in runs}) == 8
    assert runs[0].all_overrides() == ["duration_s=1.0", "control.law=paper", "vehicle.max_accel_mps2=50.0", "seed=4"]


@pytest.mark.parametrize("args,field", [
    (["--grid", "control.law=paper,pid"], "--grid control.law=pid: control.law"),
    (["--grid", "vehicle.mass_kg=5.0,-1"], "--grid vehicle.mass_kg=-1: vehicle.mass_kg"),
    (["--seeds", "9:1"], "--seeds"),
    (["--grid", "nonsense"], "--grid 'nonsense'"),
])
def test_bad_sweep_input_is_one_line_and_exit_2_before_anything_runs(args, field, tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["sweep", "exp1", "--out", str(out), "--quiet"] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("swarmshape: sweep: ") and field in err[0]
    assert not out.exists()


def test_local_cluster_rows_equal_serial_runs_and_swarmshape_run_and_resume(tmp_path):
    missing_csv = tmp_path / "missing.csv"
    plan = SweepPlan("exp1", (0, 1), parse_grid(["control.law=paper,braking"]), SHORT)
    broken = SweepPlan("exp1", (0,), parse_grid([f"formations.v.path='{missing_csv}'"]),
                       SHORT + ("formations.v.shape='csv'",))
    parallel, serial = tmp_path / "parallel", tmp_path / "serial"
    outcome = execute(plan, parallel, workers=2, progress=False)
    assert outcome.total == 4 and len(outcome.ran) == 4 and outcome.skipped == 0 and outcome.failed == 0
    execute_serial(plan, serial)
    a, b = _rows(parallel), _rows(serial)
    assert a.keys() == b.keys()
    for run_id in a:
        assert _comparable(a[run_id]) == _comparable(b[run_id])
    # a row is what `swarmshape run` gives for the same scenario, overrides and seed
    spec = plan.runs()[3]
    summary = simulate(resolve_scenario("exp1", spec.all_overrides())).summary()
    from swarmshape.io import to_json
    expected = json.loads(to_json(summary))
    expected.pop("wall_time_s"), expected.pop("assignment_solve_ms"), expected.pop("safety_filter_ms", None)
    assert _comparable(a[spec.run_id])[1] == expected
    assert a[spec.run_id]["param.control.law"] == "braking" and a[spec.run_id]["seed"] == 1
    # resume: only the missing rows run again, nothing is duplicated
    removed = [r.run_id for r in plan.runs()[1:3]]
    for run_id in removed:
        (parallel / "rows" / f"{run_id}.parquet").unlink()
    again = execute(plan, parallel, workers=2, progress=False)
    assert sorted(again.ran) == sorted(removed) and again.skipped == 2
    resumed = pq.read_table(parallel / "results.parquet")
    assert resumed.num_rows == 4 and len(set(resumed.column("run_id").to_pylist())) == 4
    # --keep-runs: each run's folder beside the table, the same summary as its row
    kept = execute_serial(SweepPlan("exp1", (3,), (), SHORT), tmp_path / "kept", keep_runs=True)
    folder = tmp_path / "kept" / "runs" / kept.ran[0]
    assert (folder / "trajectories.npz").exists()
    assert json.loads((folder / "summary.json").read_text())["seed"] == 3
    # a failing run is a row with its error, not a crashed sweep
    failed = execute_serial(broken, tmp_path / "broken")
    assert failed.failed == 1
    row = pq.read_table(tmp_path / "broken" / "results.parquet").to_pylist()[0]
    assert not row["completed"] and "missing.csv" in row["error"] and np.isnan(row["min_separation_m"])


def _start(command, log):
    return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _scheduler_address(path, deadline: float) -> str:
    """The scheduler's address once its file is written whole: the file exists before the scheduler
    has written it (reading it at once found it empty in 1 of 18 repeats)."""
    while time.time() < deadline:
        try:
            return json.loads(path.read_text())["address"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            time.sleep(0.1)
    raise AssertionError(f"no scheduler address in {path} within the deadline")


def test_scheduler_in_separate_processes_survives_a_killed_worker(tmp_path):
    scheduler_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "cluster.log", "w")
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    worker = [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file", str(scheduler_file),
              "--nworkers", "1", "--nthreads", "1", "--no-dashboard"]
    processes = [_start(dask + ["--scheduler-file", str(scheduler_file), "--host", "127.0.0.1", "--port", "0",
                                "--no-dashboard"], log)]
    try:
        deadline = time.time() + 60
        address = _scheduler_address(scheduler_file, deadline)
        processes += [_start(worker, log), _start(worker, log)]
        out = tmp_path / "sweep"
        command = [sys.executable, "-m", "swarmshape.cli", "sweep", "exp1", "--seeds", "0:8", "--out", str(out),
                   "--scheduler", address, "--quiet", "--no-report", "--set", "swarm.n_drones=10",
                   "--set", "duration_s=20.0"]
        sweep = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        while not list((out / "rows").glob("*.parquet")) and time.time() < deadline and sweep.poll() is None:
            time.sleep(0.1)
        assert sweep.poll() is None  # still running: the kill below lands mid-sweep
        os.killpg(processes[1].pid, signal.SIGKILL)  # a worker dies (with its task) mid-sweep
        stdout, stderr = sweep.communicate(timeout=240)
        assert sweep.returncode == 0, stderr
        table = pq.read_table(out / "results.parquet")
        assert table.num_rows == 8 and sorted(table.column("seed").to_pylist()) == list(range(8))
        assert all(e is None for e in table.column("error").to_pylist())
        # a fresh folder: all 8 were run by this sweep (the killed worker's task again elsewhere), none skipped
        assert f"sweep: 8 run now, 0 already done, 0 failed (rows with an error) -> {out / 'results.parquet'}" in stdout
        # and each row is the run itself: the same as running the same plan serially, here
        serial = tmp_path / "serial"
        execute_serial(SweepPlan("exp1", tuple(range(8)), (), ("swarm.n_drones=10", "duration_s=20.0")), serial)
        rows, expected = _rows(out), _rows(serial)
        assert rows.keys() == expected.keys() and len(rows) == 8
        for run_id, row in rows.items():
            assert _comparable(row) == _comparable(expected[run_id])
            assert row["completed"] and json.loads(row["summary_json"])["duration_s"] == 20.0
    finally:
        for process in processes:
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        log.close()
