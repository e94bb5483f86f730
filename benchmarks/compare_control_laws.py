"""The paper's thrust law vs our braking law on Experiment 1, same a_max, side by side.

Run:  python benchmarks/compare_control_laws.py [--scenario exp1] [--set dynamics.thrust_cone=false]

For each law, with KM at every control step (the paper's loop) and only at t = 0 (``on_change``,
which isolates the control law from slot swaps): assembly time (every follower within tolerance for good), follower 1's per-axis
convergence (the paper's Figure 5), the largest overshoot past the slot after first reaching it,
closest approach, and path length. Overshoot is measured per follower as the largest distance to
its slot after the first time it came within tolerance, while it keeps that slot (a slot change
is a new target, not an overshoot).
"""

from __future__ import annotations

import argparse

import numpy as np

from swarmshape.analysis.metrics import slot_error
from swarmshape.model import resolve_scenario
from swarmshape.sim import simulate


def overshoot_m(result) -> float:
    """Largest distance to the slot after a follower first reached it, while it keeps that slot."""
    distance = np.linalg.norm(slot_error(result)[:, 1:], axis=2)
    slots = result.slot_of[:, 1:]
    within = distance <= result.scenario.tolerance_m
    worst = 0.0
    for follower in range(distance.shape[1]):  # analysis of a finished run, not a time step
        first = np.argmax(within[:, follower])
        if within[first, follower]:
            same_slot = slots[first:, follower] == slots[first, follower]
            worst = max(worst, float(np.nanmax(distance[first:, follower][same_slot])))
    return worst


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="exp1")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="an override for every run, e.g. dynamics.thrust_cone=false (the paper's vehicle)")
    args = parser.parse_args(argv)
    print(f"{'law':<8} {'KM policy':<11} {'assembled s':>11} {'follower 1 conv. x/y/z s':>25} {'overshoot m':>12} "
          f"{'min sep m':>10} {'total path km':>14}")
    for policy, law in [(p, l) for p in ("every_step", "on_change") for l in ("paper", "braking")]:
        result = simulate(resolve_scenario(args.scenario, args.overrides + [f"control.law='{law}'",
                                                                             f"assignment.policy='{policy}'"]))
        s = result.summary()
        assembled = s["phases"][0]["assembled_s"]
        conv = "/".join("-" if c is None else f"{c:.1f}" for c in s["tracked_follower"]["convergence_s"])
        print(f"{law:<8} {policy:<11} {('never' if assembled is None else f'{assembled:.1f}'):>11} {conv:>25} "
              f"{overshoot_m(result):12.1f} {s['min_separation_m']:10.2f} {s['total_path_length_m'] / 1e3:14.1f}")
    print(f"\nsame scenario, seed and a_max = {result.scenario.vehicle.max_accel_mps2:g} m/s^2; "
          f"tolerance {result.scenario.tolerance_m:g} m")


if __name__ == "__main__":
    main()
