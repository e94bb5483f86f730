"""``swarmshape export RUN_DIR --format skybrush|crazyswarm2|csv|parquet --out PATH`` and
``swarmshape import-skybrush SHOW --out slots.csv``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

__all__ = ["add_parsers", "run_export", "run_import"]


def add_parsers(sub) -> None:
    export = sub.add_parser("export", help="a run as Skybrush CSV, Crazyswarm2 polynomials, a CSV or a Parquet table")
    export.add_argument("run_dir", type=Path)
    export.add_argument("--format", required=True, choices=("skybrush", "crazyswarm2", "csv", "parquet"))
    export.add_argument("--out", type=Path, required=True,
                        help="skybrush: a .zip (or a folder); crazyswarm2: a folder; csv / parquet: a file")
    export.add_argument("--scale", type=float, default=1.0, help="crazyswarm2: shrink the run by this factor (e.g. 0.01)")
    export.add_argument("--origin", default="0,0,0", help="crazyswarm2: where the run's floor centre goes, m: X,Y,Z")
    export.add_argument("--max-deviation", type=float, default=0.05,
                        help="crazyswarm2: largest distance of the polynomials from the (scaled) path, m")
    imported = sub.add_parser("import-skybrush", help="a Skybrush show's positions at one moment as formation slots (CSV)")
    imported.add_argument("show", type=Path, help="a .zip of Skybrush CSVs, or a folder of them")
    imported.add_argument("--out", type=Path, required=True, help="x,y,z CSV for a shape = \"csv\" formation")
    imported.add_argument("--at", type=float, default=None, help="time in the show, s (default: each drone's first row)")
    imported.add_argument("--centre", action="store_true", help="move the points' centroid to the origin")
    export.set_defaults(handler=run_export)
    imported.set_defaults(handler=run_import)


def _fail(command: str, message: str) -> int:
    print(f"swarmshape: {command}: {message}", file=sys.stderr)
    return 2


def run_export(args) -> int:
    from swarmshape.io import RunReadError, load_run

    try:
        origin = [float(v) for v in args.origin.split(",")]
        if len(origin) != 3 or not np.isfinite(origin).all():
            raise ValueError
    except ValueError:
        return _fail("export", f"--origin: expected X,Y,Z in metres, got {args.origin!r}")
    if not (args.scale > 0 and np.isfinite(args.scale)):
        return _fail("export", f"--scale: must be a positive number, got {args.scale}")
    if not (args.max_deviation > 0 and np.isfinite(args.max_deviation)):
        return _fail("export", f"--max-deviation: must be a positive number of metres, got {args.max_deviation}")
    try:
        run = load_run(args.run_dir)
    except RunReadError as error:
        return _fail("export", str(error))
    if args.format == "skybrush":
        from swarmshape.shows import export_skybrush

        path = export_skybrush(run, args.out)
        print(f"wrote {path}: {run.n_drones} drones x {run.n_frames} samples (Skybrush CSV, Time_msec,X,Y,Z,R,G,B)")
    elif args.format == "crazyswarm2":
        return _crazyswarm2(run, args, origin)
    else:
        _table(run, args.format, args.out)
        print(f"wrote {args.out}")
    return 0


def _table(run, kind, out: Path):
    from types import SimpleNamespace

    from swarmshape.io import write_csv_table, write_parquet_table

    table = SimpleNamespace(time=run.time, position=run.position, velocity=run.velocity, slot_of=run.slot_of)
    return (write_parquet_table if kind == "parquet" else write_csv_table)(table, out)


def _crazyswarm2(run, args, origin) -> int:
    from tqdm import tqdm

    from swarmshape.shows import CRAZYFLIE_HEADER, CRAZYFLIE_MAX_PIECES, fit_poly7, room_transform
    from swarmshape.io import write_atomic
    from swarmshape.viz import quantisation

    low, step = quantisation(run)
    reference, origin = room_transform(low, low + 65534 * step, args.scale, origin)
    position = np.asarray(run.position, float)
    velocity = np.asarray(run.velocity, float)
    alive = np.asarray(run.alive)
    args.out.mkdir(parents=True, exist_ok=True)
    worst, pieces = 0.0, []
    for drone in tqdm(range(run.n_drones), desc="crazyswarm2", unit="drone", disable=run.n_drones < 50):
        flying = np.nonzero(alive[:, drone])[0]
        if flying.size < 2:
            continue
        frames = flying[: int(np.argmax(np.diff(np.append(flying, -1)) != 1)) + 1]  # until it is lost
        fit = fit_poly7(run.time[frames] - run.time[frames[0]], origin + args.scale * (position[frames, drone] - reference),
                        args.scale * velocity[frames, drone], args.max_deviation)
        worst, pieces = max(worst, fit.max_deviation_m), pieces + [len(fit.durations)]
        rows = fit.rows()
        text = CRAZYFLIE_HEADER + "\n" + "\n".join(",".join(f"{value:.9g}" for value in row) for row in rows) + "\n"
        write_atomic(args.out / f"cf_{drone:03d}.csv", lambda handle, text=text: handle.write(text.encode()))
    over = sum(count > CRAZYFLIE_MAX_PIECES for count in pieces)
    print(f"wrote {len(pieces)} trajectories to {args.out}: pieces per drone {min(pieces)}-{max(pieces)}, "
          f"max deviation {worst * 100:.2f} cm (limit {args.max_deviation * 100:g} cm)"
          + (f"; {over} need more than the Crazyflie's ~{CRAZYFLIE_MAX_PIECES} pieces of memory: upload in parts"
             if over else ""))
    return 0


def run_import(args) -> int:
    from swarmshape.shows import SkybrushFormatError, skybrush_keyframe, write_points_csv

    try:
        points = skybrush_keyframe(args.show, args.at)
    except SkybrushFormatError as error:
        return _fail("import-skybrush", str(error))
    if args.centre:
        points = points - points.mean(axis=0)
    write_points_csv(points, args.out)
    print(f"wrote {args.out}: {points.shape[0]} slots (use formations.NAME.shape=csv, path={args.out})")
    return 0
