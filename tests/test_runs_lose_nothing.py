"""Runs lose nothing: whatever ends a run (Ctrl-C once or twice, an error mid-run, a full disk), the
recording is consistent, summary.json says ``completed: false`` and why, and the exit status says
what happened (130 interrupted, 1 a failed run, 2 bad input only)."""

import errno
import json
import os
import signal

import h5py
import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model import resolve_scenario
from swarmshape.sim import SimulationError, simulate
from swarmshape.sim.matching_policy import MatchingPolicy

SHORT = ["--set", "swarm.n_drones=12", "--set", "duration_s=4.0"]
PER_FRAME_NPZ = ("time_s", "position_m", "velocity_mps", "accel_mps2", "accel_achieved_mps2", "thrust_n", "slot_of",
                 "slot_position_m", "formation_index", "leader_id", "alive", "rotor_speed_max_radps")


def _run(out, record, *extra):
    """``swarmshape run exp1`` in-process; a KeyboardInterrupt that escapes is a result, not the end of pytest."""
    try:
        return main(["run", "exp1", "--out", str(out), "--quiet", "--no-figures", "--record", record] + SHORT
                    + list(extra))
    except KeyboardInterrupt:
        return "KeyboardInterrupt escaped"


def _frames(out) -> int:
    """The number of frames of the run's recording, after checking every per-frame array has it."""
    if (out / "trajectories.h5").exists():
        with h5py.File(out / "trajectories.h5", "r") as handle:
            lengths = {k: handle[k].shape[0] for k in handle if isinstance(handle[k], h5py.Dataset)}
        assert len(lengths) == 13
    else:
        with np.load(out / "trajectories.npz") as data:
            lengths = {k: data[k].shape[0] for k in PER_FRAME_NPZ}
    assert len(set(lengths.values())) == 1, lengths
    return lengths["time"] if "time" in lengths else lengths["time_s"]


def _summary(out) -> dict:
    return json.loads((out / "summary.json").read_text())


def _fail_matching_at(monkeypatch, at_s, make_error):
    """The matching stage (the solver) raises ``make_error()`` from ``at_s`` on."""
    real = MatchingPolicy.update

    def update(self, t, *args, **kwargs):
        if t >= at_s - 1e-9:
            raise make_error()
        return real(self, t, *args, **kwargs)

    monkeypatch.setattr(MatchingPolicy, "update", update)


@pytest.mark.parametrize("record", ["stream", "memory"])
@pytest.mark.parametrize("error", [RuntimeError("the solver gave up"), ValueError("cost matrix: NaN")])
def test_an_error_mid_run_is_a_failed_run_with_its_outputs(tmp_path, capsys, monkeypatch, record, error):
    _fail_matching_at(monkeypatch, 2.0, lambda: error)
    out = tmp_path / "run"
    assert _run(out, record) == 1  # a failed run, not a bad scenario (2)
    summary = _summary(out)
    assert summary["completed"] is False
    assert summary["stop_reason"] == f"failed at t = 2.00 s: {type(error).__name__}: {error}"
    assert _frames(out) == 20  # t = 0.0 ... 1.9 s: every frame before the failing step, in every array
    assert (out / ("trajectories.parquet" if record == "stream" else "trajectories.csv")).exists()
    assert f"failed at t = 2.00 s: {type(error).__name__}" in capsys.readouterr().err


def test_an_error_while_building_the_results_is_a_failed_run_not_bad_input(tmp_path, capsys, monkeypatch):
    """A ValueError after the last step (building the result) exited 2, the code for a bad scenario."""
    import swarmshape.sim.loop as loop

    def broken(*args, **kwargs):
        raise ValueError("a summary figure is NaN")

    monkeypatch.setattr(loop, "_result", broken)
    assert _run(tmp_path / "run", "memory") == 1
    err = capsys.readouterr().err
    assert "simulated to t = 4.00 s, but its results could not be built: ValueError: a summary figure is NaN" in err


def test_the_library_keeps_the_partial_run_and_the_cause(monkeypatch):
    _fail_matching_at(monkeypatch, 0.0, lambda: RuntimeError("no matching"))  # before the first frame
    with pytest.raises(SimulationError) as stopped:
        simulate(resolve_scenario("exp1", ["swarm.n_drones=6", "duration_s=1.0"]))
    assert isinstance(stopped.value.__cause__, RuntimeError) and not stopped.value.interrupted
    partial = stopped.value.partial
    assert not partial.completed and partial.stop_reason.startswith("failed at t = 0.00 s: RuntimeError")
    assert partial.time.tolist() == [0.0] and partial.position.shape == (1, 6, 3)  # the start, kept
    assert partial.summary()["completed"] is False


def _interrupt():
    os.kill(os.getpid(), signal.SIGINT)


@pytest.mark.parametrize("record", ["stream", "memory"])
def test_ctrl_c_then_ctrl_c_again_while_the_recording_is_finished(tmp_path, monkeypatch, record):
    """The first Ctrl-C stops the run at t = 2 s; the second arrives while the recording is being
    finished (a dataset resized: the frames still buffered), then a third while the outputs are written."""
    real_update, real_resize = MatchingPolicy.update, h5py.Dataset.resize
    stopped = []

    def update(self, t, *args, **kwargs):
        if t >= 2.0 - 1e-9 and not stopped:
            stopped.append(t)
            _interrupt()
        return real_update(self, t, *args, **kwargs)

    def resize(self, *args, **kwargs):
        real_resize(self, *args, **kwargs)
        if stopped and len(stopped) == 1:
            stopped.append("again")
            _interrupt()

    monkeypatch.setattr(MatchingPolicy, "update", update)
    monkeypatch.setattr(h5py.Dataset, "resize", resize)
    import swarmshape.io.trajectories as tables

    table = "write_parquet_table" if record == "stream" else "write_csv_table"
    real_table = getattr(tables, table)

    def write_table(*args, **kwargs):
        _interrupt()
        return real_table(*args, **kwargs)

    monkeypatch.setattr(tables, table, write_table)
    out = tmp_path / "run"
    assert _run(out, record) == 130
    if record == "stream":
        assert stopped == [2.0, "again"]  # the second Ctrl-C came while the file was finished
    summary = _summary(out)
    assert summary["completed"] is False and summary["stop_reason"] == "interrupted at t = 2.00 s"
    assert _frames(out) == 20
    assert (out / ("trajectories.parquet" if record == "stream" else "trajectories.csv")).exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # left as it was


def test_a_full_disk_mid_run_keeps_the_frames_written_whole(tmp_path, monkeypatch):
    """The disk fills during the second flush of trajectories.h5 (64 frames a flush): the datasets
    written by then are longer than the others; the file ends with the first 64 frames in every one."""
    writes = []
    real = h5py.Dataset.__setitem__

    def setitem(self, key, value):
        writes.append(self.name)
        if len(writes) > 13 + 3:  # the first flush's 13 datasets and 3 of the second
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, key, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", setitem)
    out = tmp_path / "run"
    assert _run(out, "stream", "--set", "duration_s=15.0") == 1
    assert _frames(out) == 64
    summary = _summary(out)
    assert summary["completed"] is False
    assert summary["stop_reason"].startswith("failed at t = 12.70 s: OSError: [Errno 28] No space left on device; "
                                             "the recording keeps the 64 frames written whole (to t = 6.30 s)")


def test_a_full_disk_while_the_trajectories_are_written(tmp_path, monkeypatch, capsys):
    def savez(handle, **arrays):
        handle.write(b"PK\x03\x04 half a file")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", savez)
    out = tmp_path / "run"
    assert _run(out, "memory") == 1
    summary = _summary(out)
    assert summary["completed"] is False
    assert summary["stop_reason"] == "trajectories not written (OSError: [Errno 28] No space left on device)"
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # nothing half-written beside it
    assert "trajectories not written" in capsys.readouterr().err


def test_bad_input_is_still_exit_2_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(out, "stream", "--set", "dt_s=0") == 2
    assert not out.exists()
    missing = tmp_path / "missing.csv"
    assert _run(out, "stream", "--set", "formations.v.shape='csv'", "--set", f"formations.v.path='{missing}'") == 2
    assert "formations.v.path" in capsys.readouterr().err


def test_a_ctrl_c_whose_exception_is_swallowed_still_stops_the_run(tmp_path, monkeypatch):
    """Python drops an exception raised while it runs a weakref callback or ``__del__``: the loop
    must still stop, at its next step, and say it was interrupted."""
    real_update = MatchingPolicy.update
    sent = []

    def update(self, t, *args, **kwargs):
        if t >= 2.0 - 1e-9 and not sent:
            sent.append(t)
            try:
                _interrupt()
            except KeyboardInterrupt:
                pass  # swallowed, as in a __del__
        return real_update(self, t, *args, **kwargs)

    monkeypatch.setattr(MatchingPolicy, "update", update)
    out = tmp_path / "run"
    assert _run(out, "memory") == 130
    summary = _summary(out)
    assert summary["completed"] is False and summary["stop_reason"].startswith("interrupted at t = 2.0")


def test_the_table_of_a_run_stopped_early_says_where_not_the_scenarios_duration(tmp_path, capsys, monkeypatch):
    """It said 'wall time 1.94 s for 60 s simulated' of a run stopped at 47.74 s (review)."""
    _fail_matching_at(monkeypatch, 2.0, lambda: RuntimeError("the solver gave up"))
    assert _run(tmp_path / "run", "memory") == 1
    table = capsys.readouterr().out
    assert "the run stopped early of its 4 s: failed at t = 2.00 s: RuntimeError: the solver gave up" in table
    assert "s for 4 s simulated" not in table


def test_a_run_that_fails_into_a_finished_run_leaves_it_untouched(tmp_path, capsys, monkeypatch):
    """Issue 33: the old run stays whole and readable; the new one is in OUT.partial, said in one line."""
    out = tmp_path / "run"
    assert _run(out, "memory") == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    _fail_matching_at(monkeypatch, 2.0, lambda: RuntimeError("the solver gave up"))
    assert _run(out, "stream") == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # not a byte changed
    partial = tmp_path / "run.partial"
    assert _summary(partial)["completed"] is False and _frames(partial) == 20
    err = capsys.readouterr().err
    assert f"the run did not finish: it is in {partial}; {out} keeps the previous run" in err


def test_a_finished_run_replaces_the_folder_whole(tmp_path):
    """A streamed run's trajectories.h5 and .parquet must not survive beside a later in-memory run."""
    out = tmp_path / "run"
    assert _run(out, "stream") == 0
    assert (out / "trajectories.h5").exists()
    (out / "notes.txt").write_text("an older file")
    assert _run(out, "memory") == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["summary.json", "trajectories.csv", "trajectories.npz"]
    assert _summary(out)["completed"] is True and _frames(out) > 20
    assert not (tmp_path / "run.partial").exists() and not (tmp_path / "run.old").exists()


def test_a_killed_run_leaves_the_previous_run_whole(tmp_path):
    """SIGKILL mid-run (nothing can be caught): the folder keeps the finished run, bit for bit."""
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    assert _run(out, "memory") == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    process = subprocess.Popen([sys.executable, "-m", "swarmshape.cli", "run", "exp1", "--out", str(out), "--quiet",
                                "--no-figures", "--record", "stream", "--set", "swarm.n_drones=12",
                                "--set", "duration_s=600"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = tmp_path / "run.partial"
    deadline = time.monotonic() + 120
    while not (partial / "trajectories.h5").exists() and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.1)
    assert process.poll() is None, "the run ended before it could be killed"
    time.sleep(1.0)  # well inside the run
    process.kill()
    process.wait(timeout=30)
    assert (partial / "trajectories.h5").exists()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _run(out, "memory") == 0  # the next run clears the leftover and takes the folder
    assert not partial.exists() and _summary(out)["completed"] is True


def test_out_that_is_a_file_is_a_usage_error(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("not a folder")
    assert _run(target, "memory") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out:" in err[0] and "is a file" in err[0]
    assert target.read_text() == "not a folder"
