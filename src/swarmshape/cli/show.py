"""``swarmshape check-show SHOW``: Skybrush's show checks in continuous time.

SHOW is a ``.skyc``, a zipped Skybrush CSV show (or a folder of its CSVs), or a run folder. Exit
status 0 when every limit holds, 1 when one fails (the findings name the drones, the time and the
value), 2 for an unreadable show or a bad option (one line, no traceback).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

__all__ = ["add_parsers", "run_check_show"]

_OPTIONS = (("min_distance", "min_distance_m", "m, between drones (Skybrush Studio: 3)"),
            ("max_velocity_xy", "max_velocity_xy_mps", "m/s, horizontal (10)"),
            ("max_velocity_z", "max_velocity_z_mps", "m/s, vertical, down (and up unless --max-velocity-z-up) (2)"),
            ("max_velocity_z_up", "max_velocity_z_up_mps", "m/s, vertical, up (default: --max-velocity-z)"),
            ("max_acceleration", "max_acceleration_mps2", "m/s² (4)"),
            ("max_altitude", "max_altitude_m", "m, the ceiling (150)"),
            ("min_nav_altitude", "min_nav_altitude_m", "m: no sideways motion below it, and distances are checked "
                                                       "only between drones at or above it (2.5)"),
            ("vertical_scale", "vertical_scale", "downwash: distances are sqrt(dx² + dy² + (dz/s)²), the safety region "
                                                 "s times as tall as wide (1: Skybrush's, Euclidean)"))


def add_parsers(sub) -> None:
    check = sub.add_parser(
        "check-show", help="Skybrush's show checks (distance, speeds, acceleration, altitude) in continuous time",
        description="Defaults are Skybrush Studio for Blender's, replaced by the show file's settings.validation, "
                    "replaced by these options. Exit status: 0 every limit holds; 1 one fails; 2 an unreadable show "
                    "or a bad option.")
    check.add_argument("show", type=Path, help="a .skyc, a zipped Skybrush CSV show (or its folder), or a run folder")
    for option, _, help_text in _OPTIONS:
        check.add_argument(f"--{option.replace('_', '-')}", type=float, default=None, help=help_text)
    check.add_argument("--proximity-all", action="store_true",
                       help="check distances at every moment, also below the minimum navigation altitude")
    check.add_argument("--list", type=int, default=5, metavar="N", help="worst findings listed per kind (default 5)")
    check.add_argument("--report", type=Path, default=None,
                       help="also write the whole result (every finding) as JSON to this file")
    check.set_defaults(handler=run_check_show)


def _fail(message: str) -> int:
    print(f"swarmshape: check-show: {message}", file=sys.stderr)
    return 2


def run_check_show(args) -> int:
    from swarmshape.io import to_json, write_atomic
    from swarmshape.shows import STUDIO_LIMITS, ShowFormatError, check_show, load_show

    if args.list < 0:
        return _fail(f"--list: must be 0 or more, got {args.list}")
    try:
        show = load_show(args.show)
    except ShowFormatError as error:
        return _fail(str(error))
    try:
        limits = STUDIO_LIMITS.with_file(show.validation)
    except ValueError as error:
        return _fail(f"{args.show}: {error}")
    try:
        given = {field: getattr(args, option) for option, field, _ in _OPTIONS if getattr(args, option) is not None}
        limits = replace(limits, proximity_all=args.proximity_all or limits.proximity_all, **given)
    except ValueError as error:
        field, _, message = str(error).rpartition(": ")
        option = next((o for o, f, _ in _OPTIONS if field.endswith(f)), None)
        return _fail(f"--{option.replace('_', '-')}: {message}" if option is not None else str(error))
    result = check_show(show, limits)
    print("\n".join(result.lines(args.list)))
    if args.report is not None:
        text = to_json(result.to_dict(), indent=1)
        write_atomic(args.report, lambda handle: handle.write(text.encode()))
    return 0 if result.passed else 1
