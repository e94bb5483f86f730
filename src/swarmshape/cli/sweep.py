"""``swarmshape sweep`` and ``swarmshape sweep-report``: argument parsing and the printed summary."""

from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["add_parsers", "run_sweep", "run_report"]


def add_parsers(sub) -> None:
    sweep = sub.add_parser("sweep", help="run a scenario over seeds and a grid of values on Dask; one row per run")
    sweep.add_argument("scenario", help="built-in name, scenario TOML, or a sweep TOML (with a top-level 'scenario')")
    sweep.add_argument("--seeds", default=None, help="start:stop[:step] (a Python range) or a list 3,7,9; default 0:1")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="values to sweep for one scenario key (repeatable: the cross product is run)")
    sweep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="a fixed override for every run (repeatable)")
    sweep.add_argument("--out", type=Path, required=True, help="sweep folder (rows/, results.parquet, report)")
    sweep.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="a running Dask scheduler (tcp://host:port); default: a local cluster")
    sweep.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    sweep.add_argument("--keep-runs", action="store_true", help="also write each run's folder to OUT/runs/")
    sweep.add_argument("--no-report", action="store_true", help="skip the figures and report.md")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    report = sub.add_parser("sweep-report", help="figures and report.md from a sweep folder")
    report.add_argument("out", type=Path)
    sweep.set_defaults(handler=run_sweep)
    report.set_defaults(handler=run_report)


def _is_sweep_file(text: str) -> bool:
    from swarmshape.model import TOMLDecodeError, parse_toml

    path = Path(text)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        return "scenario" in parse_toml(path.read_text(encoding="utf-8"))
    except (OSError, TOMLDecodeError):
        return False


def _plan(args):
    from swarmshape.sweep import SweepPlan, parse_grid, parse_seeds, plan_from_file

    if _is_sweep_file(args.scenario):
        plan = plan_from_file(args.scenario)
        seeds = parse_seeds(args.seeds) if args.seeds else plan.seeds
        grid = dict(plan.grid)
        grid.update(dict(parse_grid(args.grid)))
        return SweepPlan(plan.scenario, seeds, tuple(grid.items()), plan.overrides + tuple(args.overrides), plan.label)
    return SweepPlan(args.scenario, parse_seeds(args.seeds or "0:1"), parse_grid(args.grid), tuple(args.overrides),
                     Path(args.out).name)


def run_sweep(args) -> int:
    from swarmshape.sweep import SweepError

    if args.workers is not None and args.workers < 1:
        print("swarmshape: sweep: --workers: must be >= 1", file=sys.stderr)
        return 2
    try:
        plan = _plan(args)
        plan.validate()
    except SweepError as error:
        for problem in error.problems:
            print(f"swarmshape: sweep: {problem}", file=sys.stderr)
        return 2
    from swarmshape.sweep import execute

    runs = plan.runs()
    cells = len(list(plan.cells()))
    print(f"sweep: {len(runs)} runs ({cells} cell{'s' * (cells != 1)} x {len(plan.seeds)} seeds) -> {args.out}")
    try:
        outcome = execute(plan, args.out, scheduler=args.scheduler, workers=args.workers, keep_runs=args.keep_runs,
                          progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"swarmshape: sweep: interrupted; the finished rows are in {args.out}/rows/ and the same command "
              "runs only what is missing", file=sys.stderr)
        return 130
    except OSError as error:
        print(f"swarmshape: sweep: {error}", file=sys.stderr)
        return 1
    print(f"sweep: {len(outcome.ran)} run now, {outcome.skipped} already done, {outcome.failed} failed "
          f"(rows with an error) -> {outcome.table_path}")
    if not args.no_report:
        return run_report(args)
    return 0


def run_report(args) -> int:
    from swarmshape.sweep import write_report

    try:
        written = write_report(args.out)
    except (OSError, ValueError, KeyError) as error:
        print(f"swarmshape: sweep-report: {args.out}: not a readable sweep folder ({error})", file=sys.stderr)
        return 2
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
