"""``swarmshape run [SCENARIO]``: simulate, write summary.json, trajectories and figures, print a table."""

from __future__ import annotations

import math
import shutil
import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

__all__ = ["add_parsers", "run", "summary_table"]


def add_parsers(sub) -> None:
    run_parser = sub.add_parser("run", help="simulate a scenario and write summary.json, trajectories and figures")
    run_parser.add_argument("scenario", nargs="?", default="exp1",
                            help="built-in name (exp1: V assembly, exp2: circle -> lines) or a TOML file; default exp1")
    run_parser.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario name>)")
    run_parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                            help="override a scenario value, e.g. --set control.law=paper (repeatable)")
    run_parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    run_parser.add_argument("--quiet", action="store_true", help="no progress bar")
    run_parser.add_argument("--record", choices=("auto", "memory", "stream"), default="auto",
                            help="histories in memory (float64; .npz + .csv) or streamed to trajectories.h5 (float32; "
                                 "+ .parquet); auto streams from 2,000 drones or a history above 256 MB")
    run_parser.set_defaults(handler=run)


def summary_table(summary: dict) -> str:
    """The run's summary as an aligned two-column text table."""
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
    rows += _safety_rows(summary)
    rows.append(("reassignments", summary["reassignments"]))
    rows.append(("assignment solve", f"mean {summary['assignment_solve_ms']['mean']:.3f} ms, "
                                     f"max {summary['assignment_solve_ms']['max']:.3f} ms"))
    rows.append(("path length", f"total {summary['total_path_length_m']:.0f} m, max {summary['max_path_length_m']:.0f} m"))
    rows.append(("max thrust", f"{summary['max_thrust_n']:.0f} N"))
    actuators = summary["actuators"]
    rows.append(("rotors", f"max {actuators['max_rotor_speed_radps']:.0f} rad/s, at a rotor bound (thrust, "
                           f"torque or yaw cut by the mixer) {100 * actuators['saturated_fraction']:.2f} % of "
                           "drone-steps, "
                           f"max tilt {actuators['max_tilt_deg']:.1f} deg"))
    if actuators.get("cut_measures") == "flown":  # a rigid body: what flew also differs by drag and lag
        rows.append(("thrust cone", f"cut {100 * actuators['cut_fraction']:.2f} % of drone-steps; flown differs from "
                                    f"commanded by up to {actuators['max_cut_mps2']:.1f} m/s² there (mean "
                                    f"{actuators['mean_cut_mps2']:.2f}; drag and attitude lag included)"))
    else:
        rows.append(("thrust cone", f"cut {100 * actuators['cut_fraction']:.2f} % of drone-steps, by up to "
                                    f"{actuators['max_cut_mps2']:.1f} m/s² (mean {actuators['mean_cut_mps2']:.2f})"))
    if summary.get("completed", True):
        rows.append(("wall time", f"{summary['wall_time_s']:.2f} s for {summary['duration_s']:g} s simulated"))
    else:  # not the scenario's duration: the run stopped early, and says where
        rows.append(("wall time", f"{summary['wall_time_s']:.2f} s; the run stopped early of its "
                                  f"{summary['duration_s']:g} s: {summary['stop_reason']}"))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


def _safety_rows(summary: dict) -> list:
    """The lost drones' closest approach to flying ones (not among the flying pairs above) and the
    safety verdict with the checks that failed, as ``swarmshape check`` gives them."""
    safety = summary.get("safety")
    if safety is None:
        return []
    rows = []
    falling = safety.get("falling")
    if falling is not None:
        closest = falling["min_separation_m"]
        shown = "-" if not math.isfinite(closest) else f"{closest:.2f} m"
        rows.append((f"lost drones closer than {summary['safety_distance_m']:g} m to flying ones",
                     f"{falling['close_pairs']} pairs (closest {shown})"))
    failed = [name for name, passed in safety["checks"].items() if not passed]
    rows.append(("safety", "PASS" if not failed else "FAIL: " + ", ".join(failed) + " (details: swarmshape check)"))
    return rows


def _progress_bar(scenario):
    from tqdm import tqdm

    return tqdm(total=scenario.duration_s, unit="sim s", desc=scenario.name,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]")


@contextmanager
def _writing_first(name: str):
    """Ctrl-C while what was simulated is written (summary.json, the trajectories) waits until it is
    written: each one is said and kept in the list yielded, not raised, so no file is left
    half-written or missing."""
    held = []

    def hold(signum, frame):
        held.append(signum)
        if len(held) == 1:
            try:
                print(f"swarmshape: {name}: writing what was simulated first; then it stops", file=sys.stderr)
            except RuntimeError:  # stderr was being written when the signal came: the note is only a courtesy
                pass

    previous = signal.signal(signal.SIGINT, hold) if threading.current_thread() is threading.main_thread() else None
    try:
        yield held
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def run(args) -> int:
    """``swarmshape run``: exit 0 done, 2 bad input (nothing simulated), 1 a run that failed or
    outputs that could not be written, 130 interrupted; summary.json says ``completed: false`` and
    why whenever the run stopped early, and is written whatever stopped it."""
    from swarmshape.io import publish, staging_folder, write_summary, write_trajectories
    from swarmshape.model import ScenarioError, resolve_scenario
    from swarmshape.sim import vehicle_notes

    try:
        scenario = resolve_scenario(args.scenario, args.overrides)
    except ScenarioError as error:
        for problem in error.problems:
            print(f"swarmshape: {args.scenario}: {problem}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / scenario.name
    if out.exists() and not out.is_dir():
        print(f"swarmshape: {args.scenario}: --out: {out} is a file, not a run folder", file=sys.stderr)
        return 2
    try:
        notes = vehicle_notes(scenario)
    except ValueError as error:  # a vehicle the safety filter cannot plan with: bad input, nothing simulated
        print(f"swarmshape: {args.scenario}: {error}", file=sys.stderr)
        return 2
    for note in notes:
        print(f"swarmshape: {args.scenario}: note: {note}", file=sys.stderr)
    try:  # the run is written beside its folder and takes its place when done (swarmshape.io.run_folder)
        staging = staging_folder(out)
    except NotADirectoryError as error:
        print(f"swarmshape: {args.scenario}: --out: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"swarmshape: {args.scenario}: --out: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    result, status = _simulate(args, scenario, staging)
    if result is None:
        shutil.rmtree(staging, ignore_errors=True)  # nothing simulated: nothing written, the old run untouched
        return status
    with _writing_first(args.scenario) as held:
        summary, written = result.summary(), []
        try:
            written = list(write_trajectories(result, staging))
        except OSError as error:
            reason = f"trajectories not written ({type(error).__name__}: {error})"
            print(f"swarmshape: {args.scenario}: {reason}", file=sys.stderr)
            summary = {**summary, "completed": False,
                       "stop_reason": "; ".join(r for r in (summary["stop_reason"], reason) if r)}
            status = status or 1
        try:
            write_summary(summary, staging)
        except OSError as error:
            print(f"swarmshape: {args.scenario}: summary.json not written ({type(error).__name__}: {error}); "
                  f"what was written is in {staging}", file=sys.stderr)
            return status or 1
    if held:
        status = status or 130
    figures = not args.no_figures and result.time.size > 1 and not held
    if figures:
        from swarmshape.viz import save_figures

        try:
            save_figures(result, staging)
        except KeyboardInterrupt:
            print(f"swarmshape: {args.scenario}: interrupted while drawing the figures (the rest is written)",
                  file=sys.stderr)
            figures, status = False, status or 130
        except OSError as error:
            print(f"swarmshape: {args.scenario}: figures not written ({type(error).__name__}: {error})",
                  file=sys.stderr)
            figures, status = False, status or 1
    try:
        where = publish(staging, out, completed=bool(summary.get("completed")) and status == 0)
    except OSError as error:
        print(f"swarmshape: {args.scenario}: the run is in {staging}, not moved to {out} "
              f"({type(error).__name__}: {error})", file=sys.stderr)
        where, status = staging, status or 1
    if where != out:
        print(f"swarmshape: {args.scenario}: the run did not finish: it is in {where}; {out} keeps the "
              "previous run", file=sys.stderr)
    print(summary_table(summary))
    tables = f"{where}/summary.json, " + ", ".join(Path(p).name for p in written)
    print(f"wrote {tables}" + (", figures (*.png)" if figures else ""))
    return status


def _simulate(args, scenario, staging):
    """The simulation of a run recording into ``staging``: ``(result, status)``; ``result`` None when
    nothing was simulated (``status`` then the exit status, the message said)."""
    from swarmshape.model import ScenarioError
    from swarmshape.sim import SimulationError, simulate

    bar = None if args.quiet else _progress_bar(scenario)
    progress = None if bar is None else (lambda done, total: bar.update(done - bar.n))
    try:
        return simulate(scenario, progress=progress, record=args.record,
                        recording_path=staging / "trajectories.h5"), 0
    except SimulationError as error:
        if error.partial is None:  # nothing to write: the results themselves could not be built
            print(f"swarmshape: {args.scenario}: {error}", file=sys.stderr)
            return None, 1
        print(f"swarmshape: {args.scenario}: {error}; writing what was simulated", file=sys.stderr)
        return error.partial, (130 if error.interrupted else 1)
    except (ScenarioError, ValueError) as error:
        print(f"swarmshape: {args.scenario}: {error}", file=sys.stderr)
        return None, 2
    except KeyboardInterrupt:  # before the run began (its setup, compiling): nothing simulated, nothing written
        print(f"swarmshape: {args.scenario}: interrupted before the run began", file=sys.stderr)
        return None, 130
    except OSError as error:  # the recording could not even be opened (a folder not writable)
        print(f"swarmshape: {args.scenario}: {type(error).__name__}: {error}", file=sys.stderr)
        return None, 1
    finally:
        if bar is not None:
            bar.close()
