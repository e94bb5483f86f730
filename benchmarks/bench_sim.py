"""Simulation speed: wall seconds per simulated second, and the real-time factor.

Run:  python benchmarks/bench_sim.py [--sizes 120 1000 5000] [--seconds 4]

Experiment 1's scenario (V assembly from a 200 m cloud) with N drones, for a few simulated
seconds, with the two assignment policies: KM at every control step (warm-started) and only at
formation changes. N = 120 also runs the whole 80 s of Experiment 1. The spread of the cloud
grows with sqrt(N / 120) so the density stays the paper's.
"""

from __future__ import annotations

import argparse
import math

from swarmshape.model import resolve_scenario
from swarmshape.sim.loop import simulate


def run(n, seconds, policy):
    spread = 200.0 * math.sqrt(n / 120)
    scenario = resolve_scenario("exp1", [f"swarm.n_drones={n}", f"duration_s={seconds}",
                                         f"assignment.policy='{policy}'", f"swarm.initial_spread_m={spread}"])
    result = simulate(scenario)
    summary = result.summary()
    return result.wall_time_s, summary["assignment_solve_ms"]["mean"], summary["assignment_solves"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[120, 1000, 5000])
    parser.add_argument("--seconds", type=float, default=4.0)
    args = parser.parse_args(argv)
    run(12, 0.2, "every_step")  # load compiled code
    print(f"{'N':>6} {'policy':<11} {'sim s':>6} {'wall s':>8} {'wall s / sim s':>15} {'x real time':>12} {'KM mean ms':>11}")
    cases = [(120, 80.0)] + [(n, args.seconds) for n in args.sizes]
    for n, seconds in cases:
        for policy in ("every_step", "on_change"):
            wall, solve_ms, solves = run(n, seconds, policy)
            print(f"{n:>6} {policy:<11} {seconds:6.1f} {wall:8.2f} {wall / seconds:15.4f} {seconds / wall:12.3g} "
                  f"{solve_ms:11.3f}", flush=True)


if __name__ == "__main__":
    main()
