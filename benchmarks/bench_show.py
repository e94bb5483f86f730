"""The show16k targets: wall time vs simulated time, peak memory, and where the time goes.

Run:  python benchmarks/bench_show.py [--drones 16000] [--out runs/bench-show]

Runs the built-in ``show16k`` scenario (take-off grid -> sphere -> torus, 120 s, safe CAPT
transitions, per-step formation keeping, separation checked continuously) in this process,
streamed to ``OUT/trajectories.h5`` like ``swarmshape run show16k``, then writes the Parquet
table and the figures. Prints the simulation's wall time against the simulated time (target:
wall <= simulated), the whole process's peak resident memory (target <= 4 GB), the safety
verdict, and the wall time per stage (each stage function timed by wrapping it here, so the
core code carries no timers). With ``--drones`` below 16,000 the shapes are scaled to keep the
slots' spacing.
"""

from __future__ import annotations

import argparse
import functools
import math
import resource
import time
from collections import defaultdict
from pathlib import Path

from swarmshape.sim import stages
from swarmshape.io import write_summary, write_trajectories
from swarmshape.sim.recorder import StreamRecorder
from swarmshape.safety.monitor import SafetyMonitor
from swarmshape.model import resolve_scenario
from swarmshape.sim import loop as simulation

SPENT = defaultdict(float)


def _timed(owner, name, label):
    real = getattr(owner, name)

    @functools.wraps(real)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return real(*args, **kwargs)
        finally:
            SPENT[label] += time.perf_counter() - start

    setattr(owner, name, wrapper)


def _instrument():
    for name in ("apply_faults", "sense", "choose_formation", "plan_transition", "transition_reference",
                 "lookahead_slots", "slot_reference", "control_law", "safety_filter"):
        _timed(stages, name, f"stage {name}")
    _timed(SafetyMonitor, "end_interval", "separation check (continuous)")
    _timed(SafetyMonitor, "update", "monitor update (speed, altitude, buffer)")
    _timed(simulation, "step", "integrate")
    _timed(StreamRecorder, "record", "record (HDF5)")
    _timed(simulation.ActuatorLog, "update", "actuators")
    _timed(simulation.MatchingPolicy, "update", "matching (warm sparse KM)")


def _overrides(drones: int) -> list[str]:
    if drones == 16000:
        return []
    scale = math.sqrt(drones / 16000)  # shells keep their spacing: area ~ N
    return [f"swarm.n_drones={drones}", f"formations.grid.columns={max(2, round(127 * scale))}",
            f"formations.sphere.radius_m={120 * scale:.3f}", f"formations.torus.radius_m={110 * scale:.3f}",
            f"formations.torus.tube_radius_m={45 * scale:.3f}"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=16000)
    parser.add_argument("--out", type=Path, default=Path("runs/bench-show"))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a scenario override (e.g. safety.filter=none: the README's figures before the filter)")
    args = parser.parse_args(argv)
    scenario = resolve_scenario("show16k", _overrides(args.drones) + args.overrides)
    _instrument()
    result = simulation.simulate(scenario, recorder=lambda frames, n: StreamRecorder(args.out / "trajectories.h5", frames, n))
    started = time.perf_counter()
    summary = result.summary()
    write_summary(summary, args.out)
    write_trajectories(result, args.out)
    from swarmshape.viz.plotting import save_figures

    save_figures(result, args.out)
    outputs = time.perf_counter() - started
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    sim_s = scenario.duration_s
    print(f"show16k, {scenario.swarm.n_drones} drones, {sim_s:g} s simulated, dt {scenario.dt_s} s, "
          f"control every {scenario.control_period_s} s")
    print(f"  simulation wall time     {result.wall_time_s:8.1f} s  = {result.wall_time_s / sim_s:.3f} x simulated "
          f"({'met' if result.wall_time_s <= sim_s else 'NOT met'}: target <= 1)")
    print(f"  summary + Parquet + figures {outputs:5.1f} s")
    print(f"  peak resident memory     {peak_mb:8.0f} MB ({'met' if peak_mb <= 4096 else 'NOT met'}: target <= 4096 MB)")
    print(f"  safety                   {'PASS' if summary['safety']['passed'] else 'FAIL'}: min separation "
          f"{summary['min_separation_m']:.2f} m (limit {summary['safety_distance_m']:g} m), "
          f"{summary['close_pairs']} close pairs, checked continuously")
    for transition in summary["transitions"][1:]:
        print(f"  transition at {transition['at_s']:5.1f} s   {transition['route']:<6} {transition['duration_s']:5.1f} s, "
              f"CAPT precondition {'holds' if transition['capt_precondition'] else 'FAILS'}")
    for phase in summary["phases"]:
        print(f"  phase {phase['formation']:<7} @ {phase['start_s']:5.1f} s   assembled after {phase['assembled_s']} s")
    solve = summary["assignment_solve_ms"]
    print(f"  formation keeping        {summary['assignment_solves']} solves, median {solve['median']:.1f} ms, "
          f"mean {solve['mean']:.1f} ms, max {solve['max']:.0f} ms")
    print("  wall time per stage (s):")
    for label, seconds in sorted(SPENT.items(), key=lambda item: -item[1]):
        print(f"    {label:<42} {seconds:7.2f}")


if __name__ == "__main__":
    main()
