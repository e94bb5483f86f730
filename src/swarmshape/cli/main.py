"""The ``swarmshape`` command: one sub-command per module of :mod:`swarmshape.cli`, each only parsing
its arguments and calling the library.

Exit status: 0 success, 2 usage or scenario errors (one line per problem, no traceback),
1 a simulation that could not finish (or a check that failed), 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys

from swarmshape.cli import check, export, run, serve, show, sweep, view

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarmshape", description="Drone-swarm formation control (Kuhn–Munkres slots).")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in (run, check, view, sweep, serve, export, show):
        module.add_parsers(sub)
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
