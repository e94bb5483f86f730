"""``swarmshape check RUN_DIR``: print the safety report of a finished run from its summary.json.

Exit status 0 when every checked limit held, 1 when one failed, 2 for a folder without a readable summary.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from swarmshape.safety import format_safety

__all__ = ["add_parsers", "check_report", "format_safety"]


def check_report(out_dir: Path) -> int:
    path = Path(out_dir) / "summary.json"
    try:
        summary = json.loads(path.read_text())
        report = format_safety(summary)
    except (OSError, ValueError, KeyError) as error:
        print(f"swarmshape: check: {path}: not a readable run summary ({error})", file=sys.stderr)
        return 2
    print(report)
    return 0 if summary["safety"]["passed"] else 1


def add_parsers(sub) -> None:
    check = sub.add_parser("check", help="print the safety report of a finished run (exit 1 if a limit failed)")
    check.add_argument("out", type=Path, help="a run's output folder (holding summary.json)")
    check.set_defaults(handler=lambda args: check_report(args.out))
