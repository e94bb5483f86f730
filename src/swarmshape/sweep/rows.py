"""One sweep run -> one table row, exactly the summary ``swarmshape run`` would write.

``run_row(spec)`` is what a Dask task executes: it resolves the scenario with the run's overrides
and seed, simulates, and returns a flat dict: the run's id, parameters and seed, the main metrics
as typed columns, and the whole summary as JSON (``summary_json``), so nothing of the summary is
lost. A run that fails becomes a row with ``error`` set, not a crashed sweep.
"""

from __future__ import annotations

import time
import traceback


from swarmshape.sweep.plan import RunSpec

__all__ = ["run_row", "METRICS", "row_from_summary"]

#: Typed metric columns of every row (float64, NaN when absent): name -> how to read the summary.
METRICS = {
    "assembled_s": lambda s: s["phases"][0]["assembled_s"],
    "last_phase_assembled_s": lambda s: s["phases"][-1]["assembled_s"],
    "tracked_convergence_x_s": lambda s: s["tracked_follower"]["convergence_s"][0],
    "tracked_convergence_y_s": lambda s: s["tracked_follower"]["convergence_s"][1],
    "tracked_convergence_z_s": lambda s: s["tracked_follower"]["convergence_s"][2],
    "min_separation_m": lambda s: s["min_separation_m"],
    "close_pairs": lambda s: s["close_pairs"],
    "total_path_length_m": lambda s: s["total_path_length_m"],
    "max_path_length_m": lambda s: s["max_path_length_m"],
    "reassignments": lambda s: s["reassignments"],
    "solve_ms_mean": lambda s: s["assignment_solve_ms"]["mean"],
    "solve_ms_max": lambda s: s["assignment_solve_ms"]["max"],
    "faults": lambda s: len(s["faults"]),
    "faults_recovered": lambda s: sum(f["recovery_s"] is not None for f in s["faults"]),
    "max_recovery_s": lambda s: max((f["recovery_s"] for f in s["faults"] if f["recovery_s"] is not None),
                                    default=None),
    "max_speed_mps": lambda s: s["max_speed_mps"],
    "max_thrust_n": lambda s: s["max_thrust_n"],
    "max_rotor_speed_radps": lambda s: s["actuators"]["max_rotor_speed_radps"],
    "rotor_saturated_fraction": lambda s: s["actuators"]["saturated_fraction"],
    "max_tilt_deg": lambda s: s["actuators"]["max_tilt_deg"],
    "wall_time_s": lambda s: s["wall_time_s"],
}


def _number(value) -> float:
    try:
        return float("nan") if value is None else float(value)
    except (TypeError, ValueError):
        return float("nan")


def row_from_summary(spec: RunSpec, summary: dict | None, error: str | None) -> dict:
    """The table row of one run (``summary`` None for a run that failed before simulating)."""
    from swarmshape.io import to_json

    row = {"run_id": spec.run_id, "seed": spec.seed}
    row.update({f"param.{key}": value for key, value in spec.params})
    row["completed"] = bool(summary is not None and summary.get("completed") and error is None)
    row["error"] = error
    for name, read in METRICS.items():
        try:
            row[name] = _number(read(summary)) if summary is not None else float("nan")
        except (KeyError, IndexError, TypeError):
            row[name] = float("nan")
    row["separation_violated"] = bool(summary is not None and summary["close_pairs"] > 0)
    row["summary_json"] = None if summary is None else to_json(summary)
    return row


def run_row(spec: RunSpec, keep_runs_dir: str | None = None) -> dict:
    """Run one spec (on a worker) and return its row; never raises for a failing run."""
    from swarmshape.io import write_summary, write_trajectories
    from swarmshape.model import ScenarioError, resolve_scenario
    from swarmshape.sim import SimulationError, simulate

    started = time.perf_counter()
    summary, error = None, None
    try:
        scenario = resolve_scenario(spec.scenario, spec.all_overrides())
        try:
            result = simulate(scenario)
        except SimulationError as failure:
            result, error = failure.partial, f"SimulationError: {failure}"
        summary = result.summary()
        if keep_runs_dir is not None:
            from pathlib import Path

            out = Path(keep_runs_dir) / spec.run_id
            write_summary(summary, out)
            write_trajectories(result, out)
    except ScenarioError as failure:
        error = f"ScenarioError: {failure}"
    except Exception as failure:  # a failing run is a row, not a crashed sweep
        error = f"{type(failure).__name__}: {failure} ({traceback.format_exc(limit=3).splitlines()[-1]})"
    row = row_from_summary(spec, summary, error)
    row["task_seconds"] = time.perf_counter() - started
    return row


def warm_up():
    """Import the simulation and load every compiled kernel on a worker (a 0.2 s, 4-drone run of
    Experiment 1) before it gets real tasks, so no task pays for it."""
    from swarmshape.model import resolve_scenario
    from swarmshape.sim import simulate

    simulate(resolve_scenario("exp1", ["swarm.n_drones=4", "duration_s=0.2"]))
    return True
