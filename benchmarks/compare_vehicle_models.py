"""The paper's experiments under three vehicle models, side by side (README, "Flyable vehicles").

Run:  python benchmarks/compare_vehicle_models.py [--scenarios exp1 exp2] [--models paper cone quadrotor]

Models: ``paper`` — the paper's point mass, any acceleration up to a_max in any direction
(``dynamics.thrust_cone = false``); ``cone`` — the point mass flying only what its thrust cone
allows (the default); ``quadrotor`` — the rigid-body quadrotor (``dynamics.model = "quadrotor"``)
without rotor drag; ``quadrotor+drag`` — with the default rotor drag (0.3 /s at hover), which at
the experiments' 200 m/s is a 60 m/s² brake no 45° cone can hold against (the followers top out
near 63 m/s and fall behind). For each: follower 1's per-axis convergence (the paper's
Figure 5: 7, 3, 2 s in Experiment 1), the assembly time of the last phase (every follower within
tolerance for good), the closest approach, the largest tilt, the share of drone-steps whose
command was cut, and the wall time. One process, same seeds.
"""

from __future__ import annotations

import argparse

from swarmshape.model import ScenarioError, resolve_scenario
from swarmshape.sim import simulate

MODELS = {"paper": ["dynamics.thrust_cone=false"], "cone": [],
          "quadrotor": ["dynamics.model=quadrotor", "dynamics.rotor_drag_per_s=0"],
          "quadrotor+drag": ["dynamics.model=quadrotor"]}


def row(scenario_name: str, model: str, extra=()) -> str | None:
    try:
        scenario = resolve_scenario(scenario_name, MODELS[model] + list(extra))
    except ScenarioError as error:
        print(f"skipped {scenario_name} / {model}: {error}")
        return None
    summary = simulate(scenario).summary()
    conv = " / ".join("never" if c is None else f"{c:.1f}" for c in summary["tracked_follower"]["convergence_s"])
    phase = summary["phases"][-1]
    assembled = "never" if phase["assembled_s"] is None else f"{phase['assembled_s']:.1f} s"
    actuators = summary["actuators"]
    return (f"| {scenario.name} | {model} | {conv} | {phase['formation']}: {assembled} | "
            f"{summary['min_separation_m']:.2f} m | {actuators['max_tilt_deg']:.1f}° | "
            f"{100 * actuators['cut_fraction']:.1f} % | {summary['wall_time_s']:.1f} s |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["exp1", "exp2"])
    parser.add_argument("--models", nargs="+", choices=list(MODELS), default=list(MODELS))
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="an override for every run (e.g. safety.filter=none: the README's table before the filter)")
    args = parser.parse_args(argv)
    lines = ["| scenario | model | follower 1 convergence x / y / z s | assembled (last phase) | closest approach "
             "| max tilt | commands cut | wall |", "|---|---|---|---|---|---|---|---|"]
    for scenario_name in args.scenarios:
        for model in args.models:
            line = row(scenario_name, model, args.overrides)
            if line is not None:
                lines.append(line)
                print(line, flush=True)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
