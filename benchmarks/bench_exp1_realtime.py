"""Experiment 1 at show scale against real time: where a run's wall time goes, solve by solve.

Run:  python benchmarks/bench_exp1_realtime.py [--drones 16000] [--seconds 30] [--figure solves.png]

The scenario is exactly ``swarmshape run exp1 --set swarm.n_drones=N --set duration_s=S`` (the
paper's σ = 200 m cloud, a 3-layer V of 100 m spacing, the paper's objective ``sum``, an exact
certified solve at every 50 ms control step, histories streamed to HDF5 as the CLI does), run
through :func:`swarmshape.sim.loop.simulate` in this process. Reported: the run's wall time
against the simulated time (the target is wall ≤ simulated), the first (cold) solve, the
distribution of the warm per-step solves, how many drones change slot per step, and the wall time
outside the solves (the simulation itself, per simulated second). The compiled code is loaded
first, by a short run of 3,200 drones, so the first solve is the cold assembly solve alone.
``--figure`` plots each solve's time against the simulated time, with the control period marked.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

import numpy as np

from swarmshape.assignment import api
from swarmshape.model import resolve_scenario
from swarmshape.sim.loop import simulate


def scenario_for(drones: int, seconds: float, overrides=()):
    """Experiment 1 with ``drones`` drones for ``seconds`` simulated (``overrides`` applied after them)."""
    return resolve_scenario("exp1", [f"swarm.n_drones={drones}", f"duration_s={seconds}", *overrides])


def measure(scenario) -> dict:
    """One run of ``scenario``; its figures as a dict."""
    drones, seconds = scenario.swarm.n_drones, scenario.duration_s
    with tempfile.TemporaryDirectory(prefix="swarmshape-exp1-") as folder:
        result = simulate(scenario, recording_path=Path(folder) / "trajectories.h5")
        solves = np.asarray(result.assignment_solve_s, float)
        changes = np.asarray(result.slot_changes)
    period = scenario.control_period_s
    steps = np.round(changes[:, 0] / period).astype(np.int64)  # (0, 4) when nothing changed
    # changes per warm solve (control steps 1 .. solves - 1; step 0 is the first matching), zeros included
    per_step = np.bincount(steps, minlength=solves.size)[1:solves.size]
    warm = solves[1:]
    return {
        "drones": drones, "simulated_s": seconds, "wall_s": result.wall_time_s,
        "wall_per_simulated": result.wall_time_s / seconds, "solves": int(solves.size),
        "cold_solve_s": float(solves[0]) if solves.size else None,
        "warm_solve_s": _spread(warm), "control_period_s": period,
        "warm_over_period_median": float(np.median(warm)) / period if warm.size else None,
        "solve_share_of_wall": float(solves.sum()) / result.wall_time_s,
        "outside_solves_per_simulated_s": (result.wall_time_s - float(solves.sum())) / seconds,
        "slot_changes_per_step": _spread(per_step),
        "solve_times_s": solves.tolist(),
    }


def _spread(values) -> dict | None:
    values = np.asarray(values, float)
    if values.size == 0:
        return None
    quantiles = np.quantile(values, [0.1, 0.5, 0.9, 0.99])
    return {"min": float(values.min()), "p10": float(quantiles[0]), "median": float(quantiles[1]),
            "p90": float(quantiles[2]), "p99": float(quantiles[3]), "max": float(values.max()),
            "mean": float(values.mean())}


def plot(figures: dict, path: Path) -> None:
    """Each solve's wall time against the simulated time of its control step (log scale)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    solves = np.asarray(figures["solve_times_s"])
    times = np.arange(solves.size) * figures["control_period_s"]
    figure, axes = plt.subplots(figsize=(8, 4))
    axes.semilogy(times, solves, ".", markersize=3, label="solve (first: cold)")
    axes.axhline(figures["control_period_s"], color="red", linestyle="--", label="control period (real-time budget)")
    axes.set_xlabel("simulated time, s")
    axes.set_ylabel("wall time of the step's solve, s")
    axes.set_title(f"Experiment 1, {figures['drones']:,} drones: wall {figures['wall_s']:.0f} s for "
                   f"{figures['simulated_s']:g} s simulated")
    axes.legend(loc="upper right")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _seconds(value) -> str:
    return f"{value * 1e3:.1f} ms" if value < 1.0 else f"{value:.2f} s"


def report(figures: dict) -> str:
    warm, changes = figures["warm_solve_s"], figures["slot_changes_per_step"]
    lines = [f"Experiment 1, {figures['drones']:,} drones, {figures['simulated_s']:g} s simulated "
             f"({figures['solves']} solves, control period {_seconds(figures['control_period_s'])})",
             f"  wall time                 {figures['wall_s']:.1f} s = {figures['wall_per_simulated']:.2f}x simulated "
             f"(target <= 1x)",
             f"  cold first solve          {_seconds(figures['cold_solve_s'])}"]
    if warm is not None:
        lines.append(f"  warm solves               median {_seconds(warm['median'])} "
                     f"({figures['warm_over_period_median']:.1f}x the control period), p10 {_seconds(warm['p10'])}, "
                     f"p90 {_seconds(warm['p90'])}, max {_seconds(warm['max'])}")
    if changes is not None:
        lines.append(f"  drones changing slot      median {changes['median']:,.0f} a step (max {changes['max']:,.0f})")
    lines.append(f"  solves' share of wall     {100 * figures['solve_share_of_wall']:.1f} %")
    outside = figures["outside_solves_per_simulated_s"]
    lines.append(f"  outside the solves        {outside:.2f} s of wall per simulated s")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=16000)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="another scenario override, e.g. assignment.objective='sum_squared'")
    parser.add_argument("--sparse-warm-from", type=int, default=api.SPARSE_WARM_DISTANCE_MIN, metavar="N",
                        help="warm solves on distances go sparse from N drones (to measure that threshold; "
                             f"default {api.SPARSE_WARM_DISTANCE_MIN:,})")
    parser.add_argument("--json", type=Path, help="write the figures (and every solve's time) here")
    parser.add_argument("--figure", type=Path, help="plot each solve's time against the simulated time here")
    args = parser.parse_args(argv)
    if args.drones < 2 or not 0 < args.seconds < math.inf:
        parser.error("--drones must be at least 2 and --seconds positive and finite")
    if args.json and not args.json.parent.is_dir():
        parser.error(f"--json: no folder {args.json.parent}")
    if args.figure and not args.figure.parent.is_dir():
        parser.error(f"--figure: no folder {args.figure.parent}")
    try:
        scenario = scenario_for(args.drones, args.seconds, args.overrides)
    except ValueError as error:  # ScenarioError: a bad --set, one line
        parser.error(str(error).splitlines()[0])
    api.SPARSE_WARM_DISTANCE_MIN = args.sparse_warm_from
    # load the compiled code, the sparse solver's too (from 1,000 drones; warm on distances from 3,000)
    simulate(resolve_scenario("exp1", ["swarm.n_drones=3200", "duration_s=0.1"]))
    figures = measure(scenario)
    print(report(figures), flush=True)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))
    if args.figure:
        plot(figures, args.figure)


if __name__ == "__main__":
    main()
