"""Command line: ``swarmshape run [SCENARIO] [--out DIR]``, ``check``, ``formations``, ``sweep``, ``sweep-report``,
``serve``, ``plan-transition``.

Exit status: 0 success, 2 usage or scenario errors (one line per problem, no traceback),
1 a simulation that could not finish.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarmshape", description="Drone-swarm formation control (Kuhn–Munkres slots).")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a scenario and write summary.json, trajectories and figures")
    run.add_argument("scenario", nargs="?", default="exp1",
                     help="built-in name (exp1: V assembly, exp2: circle -> lines) or a TOML file; default exp1")
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario value, e.g. --set control.law=paper (repeatable)")
    run.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--record", choices=("auto", "memory", "stream"), default="auto",
                     help="histories in memory (float64; .npz + .csv) or streamed to trajectories.h5 (float32; "
                          "+ .parquet); auto streams from 2,000 drones or a history above 256 MB")
    check = sub.add_parser("check", help="print the safety report of a finished run (exit 1 if a limit failed)")
    check.add_argument("out", type=Path, help="a run's output folder (holding summary.json)")
    forms = sub.add_parser("formations", help="draw every formation template to a PNG")
    forms.add_argument("--out", type=Path, default=Path("runs/formations.png"))
    forms.add_argument("--slots", type=int, default=119)
    view = sub.add_parser("view", help="write RUN_DIR/viewer.html: the run in 3-D in any browser, offline")
    view.add_argument("run_dir", type=Path, help="a run's output folder")
    view.add_argument("--out", type=Path, default=None, help="where to write the page (default RUN_DIR/viewer.html)")
    view.add_argument("--open", action="store_true", help="open it in the default browser")
    animate = sub.add_parser("animate", help="the run as a video: 3-D view, XOY and XOZ planes (.mp4 or .gif)")
    animate.add_argument("run_dir", type=Path)
    animate.add_argument("--out", type=Path, required=True, help="run.mp4 or run.gif")
    animate.add_argument("--fps", type=float, default=20.0, help="video frames per second (default 20)")
    animate.add_argument("--speed", type=float, default=1.0, help="simulated seconds per video second (default 1)")
    animate.add_argument("--quiet", action="store_true", help="no progress bar")
    from swarmshape.cli.export import add_parsers as add_export
    from swarmshape.cli.serve import add_parsers as add_planning
    from swarmshape.cli.sweep import add_parsers as add_sweep

    add_sweep(sub)
    add_planning(sub)
    add_export(sub)
    return parser


def _summary_table(summary: dict) -> str:
    rows = [("scenario", summary["scenario"]), ("drones", summary["n_drones"]),
            ("control law", summary["control_law"]), ("leader arrival", f"{summary['leader_arrival_s']:.1f} s")]
    for phase in summary["phases"]:
        assembled = "never" if phase["assembled_s"] is None else f"{phase['assembled_s']:.2f} s"
        after = phase["max_error_after_assembly_m"]
        rows.append((f"phase {phase['formation']} @ {phase['start_s']:g} s",
                     f"assembled after {assembled}" + ("" if after is None else f", then max error {after:.3f} m")))
    tracked = summary["tracked_follower"]
    conv = ", ".join("-" if c is None else f"{c:.2f}" for c in tracked["convergence_s"])
    rows.append((f"follower {tracked['id']} convergence x/y/z", f"{conv} s"))
    rows.append(("min separation", f"{summary['min_separation_m']:.2f} m at t = {summary['min_separation_at_s']:.2f} s"))
    rows.append((f"pairs closer than {summary['safety_distance_m']:g} m", summary["close_pairs"]))
    rows.append(("reassignments", summary["reassignments"]))
    rows.append(("assignment solve", f"mean {summary['assignment_solve_ms']['mean']:.3f} ms, "
                                     f"max {summary['assignment_solve_ms']['max']:.3f} ms"))
    rows.append(("path length", f"total {summary['total_path_length_m']:.0f} m, max {summary['max_path_length_m']:.0f} m"))
    rows.append(("max thrust", f"{summary['max_thrust_n']:.0f} N"))
    actuators = summary["actuators"]
    rows.append(("rotors", f"max {actuators['max_rotor_speed_radps']:.0f} rad/s, saturated "
                           f"{100 * actuators['saturated_fraction']:.2f} % of drone-steps, "
                           f"max tilt {actuators['max_tilt_deg']:.1f} deg"))
    rows.append(("wall time", f"{summary['wall_time_s']:.2f} s for {summary['duration_s']:g} s simulated"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def _run(args) -> int:
    from swarmshape.io import write_summary, write_trajectories
    from swarmshape.model.scenario import ScenarioError, resolve_scenario
    from swarmshape.sim.loop import SimulationError, simulate

    try:
        scenario = resolve_scenario(args.scenario, args.overrides)
    except ScenarioError as error:
        for problem in error.problems:
            print(f"swarmshape: {args.scenario}: {problem}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / scenario.name
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=scenario.duration_s, unit="sim s", desc=scenario.name,
                   bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]")
    progress = None if bar is None else (lambda done, total: bar.update(done - bar.n))
    status = 0
    recorder = None
    if _streams(args.record, scenario):
        from swarmshape.sim.recorder import StreamRecorder

        recorder = lambda frames, drones: StreamRecorder(out / "trajectories.h5", frames, drones)  # noqa: E731
    try:
        result = simulate(scenario, progress=progress, recorder=recorder)
    except SimulationError as error:
        print(f"swarmshape: {args.scenario}: {error}; writing what was simulated", file=sys.stderr)
        result, status = error.partial, (130 if error.interrupted else 1)
    except (ScenarioError, ValueError) as error:
        print(f"swarmshape: {args.scenario}: {error}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    summary = result.summary()
    write_summary(summary, out)
    written = write_trajectories(result, out)
    if not args.no_figures and result.time.size > 1:
        from swarmshape.viz.plotting import save_figures

        save_figures(result, out)
    print(_summary_table(summary))
    tables = f"{out}/summary.json, " + ", ".join(Path(p).name for p in written)
    print(f"wrote {tables}" + ("" if args.no_figures else ", figures (*.png)"))
    return status


STREAM_MIN_DRONES = 2000
STREAM_MIN_BYTES = 256 << 20


def _streams(choice: str, scenario) -> bool:
    """Whether ``run --record choice`` streams: auto does from ``STREAM_MIN_DRONES`` drones or when
    the in-memory history (152 bytes per drone and frame) would pass ``STREAM_MIN_BYTES``."""
    if choice != "auto":
        return choice == "stream"
    frames = int(round(scenario.duration_s / scenario.record_period_s)) + 1
    return scenario.swarm.n_drones >= STREAM_MIN_DRONES or 152 * frames * scenario.swarm.n_drones > STREAM_MIN_BYTES


def _formations(args) -> int:
    from swarmshape.model import formations as f
    from swarmshape.viz.plotting import plot_formations, _save

    if args.slots < 1:
        print("swarmshape: --slots: must be >= 1", file=sys.stderr)
        return 2
    n = args.slots
    templates = [f.v_formation(n), f.circle_formation(n), f.lines_formation(n), f.grid_formation(n), f.sphere_formation(n)]
    _save(plot_formations(templates), args.out)
    print(f"wrote {args.out}")
    return 0


def _animate(args) -> int:
    from swarmshape.viz.animation import AnimationError, animate
    from swarmshape.io.runs import RunReadError

    try:
        path = animate(args.run_dir, args.out, fps=args.fps, speed=args.speed, progress=not args.quiet)
    except (AnimationError, RunReadError) as error:
        print(f"swarmshape: animate: {error}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


def _view(args) -> int:
    from swarmshape.io.runs import RunReadError
    from swarmshape.viz.viewer import write_viewer

    try:
        page = write_viewer(args.run_dir, args.out)
    except RunReadError as error:
        print(f"swarmshape: view: {error}", file=sys.stderr)
        return 2
    print(f"wrote {page} ({page.stat().st_size / 1e6:.1f} MB)")
    if args.open:
        import webbrowser

        webbrowser.open(page.resolve().as_uri())
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "run":
        return _run(args)
    if args.command == "view":
        return _view(args)
    if args.command == "animate":
        return _animate(args)
    if args.command in ("export", "import-skybrush"):
        from swarmshape.cli.export import run_export, run_import

        return run_export(args) if args.command == "export" else run_import(args)
    if args.command == "check":
        from swarmshape.safety.report import check_report

        return check_report(args.out)
    if args.command in ("serve", "plan-transition"):
        from swarmshape.cli.serve import run_plan_transition, run_serve

        return run_serve(args) if args.command == "serve" else run_plan_transition(args)
    if args.command in ("sweep", "sweep-report"):
        from swarmshape.cli.sweep import run_report, run_sweep

        return run_sweep(args) if args.command == "sweep" else run_report(args)
    return _formations(args)


if __name__ == "__main__":
    sys.exit(main())
