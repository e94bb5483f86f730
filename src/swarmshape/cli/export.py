"""``swarmshape export RUN_DIR --format skyc|skybrush|crazyswarm2|csv|parquet --out PATH`` and
``swarmshape import-skybrush SHOW --out slots.csv`` (SHOW: a .skyc or a zipped Skybrush CSV)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from swarmshape.shows import CRAZYFLIE_LIMITS as CRAZYFLIE_DEFAULTS

__all__ = ["add_parsers", "run_export", "run_import"]


def add_parsers(sub) -> None:
    export = sub.add_parser(
        "export", help="a run as a Skybrush .skyc or CSV, Crazyswarm2 polynomials, a CSV or a Parquet table",
        description="Exit status: 0 written; 1 crazyswarm2: the scaled show breaks the Crazyflie's limits "
                    "(one line per kind of limit, naming drones, time and value; nothing written; --force writes "
                    "it anyway); 2 a bad argument or an unreadable run.")
    export.add_argument("run_dir", type=Path)
    export.add_argument("--format", required=True, choices=("skyc", "skybrush", "crazyswarm2", "csv", "parquet"))
    export.add_argument("--out", type=Path, required=True,
                        help="skyc: a .skyc file; skybrush: a .zip (or a folder); crazyswarm2: a folder; "
                             "csv / parquet: a file")
    export.add_argument("--scale", type=float, default=1.0, help="crazyswarm2: shrink the run by this factor (e.g. 0.01)")
    export.add_argument("--origin", default="0,0,0", help="crazyswarm2: where the run's floor centre goes, m: X,Y,Z")
    export.add_argument("--max-deviation", type=float, default=0.05,
                        help="skyc, crazyswarm2: largest distance of the Bézier curves / polynomials from the "
                             "(scaled) recorded path, m (default 0.05)")
    export.add_argument("--no-lights", action="store_true",
                        help="skyc: no light programs (default: the role colours, leader orange, followers white)")
    limits = CRAZYFLIE_DEFAULTS
    export.add_argument("--ellipsoid", default=None, metavar="X,Y,Z",
                        help="crazyswarm2: radii of each drone's collision ellipsoid, m (default: the firmware's "
                             + ",".join(f"{r:g}" for r in limits.ellipsoid_radii_m) + ")")
    export.add_argument("--max-speed", type=float, default=None,
                        help=f"crazyswarm2: m/s (default {limits.max_speed_mps:g}, the PID position controller's)")
    export.add_argument("--max-accel", type=float, default=None,
                        help=f"crazyswarm2: m/s² (default {limits.max_acceleration_mps2:g})")
    export.add_argument("--max-tilt", type=float, default=None,
                        help=f"crazyswarm2: degrees from vertical (default {limits.max_tilt_deg:g}, the PID controller's)")
    export.add_argument("--force", action="store_true",
                        help="crazyswarm2: write the show even when it breaks those limits (they are still reported)")
    imported = sub.add_parser("import-skybrush", help="a Skybrush show's positions at one moment as formation slots (CSV)")
    imported.add_argument("show", type=Path, help="a Skybrush .skyc, a .zip of Skybrush CSVs, or a folder of them")
    imported.add_argument("--out", type=Path, required=True, help="x,y,z CSV for a shape = \"csv\" formation")
    imported.add_argument("--at", type=float, default=None, help="time in the show, s (default: each drone's first row)")
    imported.add_argument("--centre", action="store_true", help="move the points' centroid to the origin")
    export.set_defaults(handler=run_export)
    imported.set_defaults(handler=run_import)


def _fail(command: str, message: str) -> int:
    print(f"swarmshape: {command}: {message}", file=sys.stderr)
    return 2


def _triple(text: str) -> list[float]:
    values = [float(v) for v in text.split(",")]
    if len(values) != 3 or not np.isfinite(values).all():
        raise ValueError
    return values


_LIMIT_OPTIONS = {"ellipsoid_radii_m": "--ellipsoid", "max_speed_mps": "--max-speed",
                  "max_acceleration_mps2": "--max-accel", "max_tilt_deg": "--max-tilt"}


def _limits(args):
    """The Crazyflie's limits with the options given; raises ValueError naming the option."""
    given = {"max_speed_mps": args.max_speed, "max_acceleration_mps2": args.max_accel, "max_tilt_deg": args.max_tilt}
    if args.ellipsoid is not None:
        try:
            given["ellipsoid_radii_m"] = tuple(_triple(args.ellipsoid))
        except ValueError:
            raise ValueError(f"--ellipsoid: expected X,Y,Z radii in metres, got {args.ellipsoid!r}") from None
    try:
        return replace(CRAZYFLIE_DEFAULTS, **{key: value for key, value in given.items() if value is not None})
    except ValueError as error:
        field, _, message = str(error).partition(": ")
        raise ValueError(f"{_LIMIT_OPTIONS.get(field, field)}: {message}") from None


def run_export(args) -> int:
    from swarmshape.io import RunReadError, load_run

    try:
        origin = _triple(args.origin)
    except ValueError:
        return _fail("export", f"--origin: expected X,Y,Z in metres, got {args.origin!r}")
    if not (args.scale > 0 and np.isfinite(args.scale)):
        return _fail("export", f"--scale: must be a positive number, got {args.scale}")
    if not (args.max_deviation > 0 and np.isfinite(args.max_deviation)):
        return _fail("export", f"--max-deviation: must be a positive number of metres, got {args.max_deviation}")
    try:
        limits = _limits(args)
    except ValueError as error:
        return _fail("export", str(error))
    try:
        run = load_run(args.run_dir)
    except RunReadError as error:
        return _fail("export", str(error))
    if args.format == "skyc":
        from swarmshape.shows import export_skyc

        try:
            report = export_skyc(run, args.out, max_deviation_m=args.max_deviation, lights=not args.no_lights)
        except ValueError as error:
            return _fail("export", str(error).replace("max_deviation_m:", "--max-deviation:"))
        print(report.line())
    elif args.format == "skybrush":
        from swarmshape.shows import export_skybrush

        path = export_skybrush(run, args.out)
        print(f"wrote {path}: {run.n_drones} drones x {run.n_frames} samples (Skybrush CSV, Time_msec,X,Y,Z,R,G,B)")
    elif args.format == "crazyswarm2":
        return _crazyswarm2(run, args, origin, limits)
    else:
        from swarmshape.io import write_csv_table, write_parquet_table

        (write_parquet_table if args.format == "parquet" else write_csv_table)(run, args.out)
        print(f"wrote {args.out}")
    return 0


def _crazyswarm2(run, args, origin, limits) -> int:
    from swarmshape.shows import CrazyflieLimitError, export_crazyswarm2

    try:
        report = export_crazyswarm2(run, args.out, scale=args.scale, origin=origin, max_deviation_m=args.max_deviation,
                                    limits=limits, force=args.force, progress=True)
    except CrazyflieLimitError as refused:
        print(f"swarmshape: export: nothing written: the show at scale {args.scale:g} breaks the Crazyflie's limits "
              "(--force writes it anyway)", file=sys.stderr)
        for line in [v.describe() for v in refused.report.check.violations] + refused.report.lines()[1:]:
            print(f"  {line}", file=sys.stderr)
        return 1
    except ValueError as error:
        return _fail("export", str(error))
    print("\n".join(report.lines()))
    for violation in report.check.violations:
        print(f"written with --force, although it breaks {violation.describe()}")
    return 0


def run_import(args) -> int:
    from swarmshape.shows import ShowFormatError, show_keyframe, write_points_csv

    try:
        points = show_keyframe(args.show, args.at)
    except ShowFormatError as error:
        return _fail("import-skybrush", str(error))
    if args.centre:
        points = points - points.mean(axis=0)
    write_points_csv(points, args.out)
    print(f"wrote {args.out}: {points.shape[0]} slots (use formations.NAME.shape=csv, path={args.out})")
    return 0
