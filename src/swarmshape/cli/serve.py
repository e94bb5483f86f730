"""``swarmshape serve`` and ``swarmshape plan-transition``: the planning server and its CLI twin."""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["add_parsers", "run_serve", "run_plan_transition"]


def add_parsers(sub) -> None:
    serve = sub.add_parser("serve", help="the planning server for Skybrush Studio for Blender (match-points, plan-transition, "
                                          "plan-takeoff, decompose, plan-landing, plan-smart-rth)")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only)")
    serve.add_argument("--port", type=int, default=8000)
    plan = sub.add_parser("plan-transition", help="plan a collision-safe transition between two CSV point sets")
    plan.add_argument("source", type=Path, help="CSV of x, y, z (m), one point per row; an optional header")
    plan.add_argument("target", type=Path)
    plan.add_argument("--max-velocity-xy", type=float, default=8.0, help="m/s (default 8)")
    plan.add_argument("--max-velocity-z", type=float, default=3.0, help="m/s, downwards (default 3)")
    plan.add_argument("--max-velocity-z-up", type=float, default=None, help="m/s, upwards (default: as down)")
    plan.add_argument("--max-accel", type=float, default=4.0, help="m/s^2 (default 4)")
    plan.add_argument("--out", type=Path, default=None, help="write the plan as JSON here (default: stdout)")
    serve.set_defaults(handler=run_serve)
    plan.set_defaults(handler=run_plan_transition)


def run_serve(args) -> int:
    if not 0 < args.port < 65536:
        print(f"swarmshape: serve: --port: must be 1-65535, got {args.port}", file=sys.stderr)
        return 2
    from swarmshape.serve import run_server

    print(f"swarmshape serve: http://{args.host}:{args.port}/api/v1 (Skybrush Studio: set the server URL to this; "
          "the planners load first)")
    try:
        run_server(args.host, args.port)
    except KeyboardInterrupt:
        return 130
    except OSError as error:
        print(f"swarmshape: serve: {error}", file=sys.stderr)
        return 1
    return 0


def run_plan_transition(args) -> int:
    from swarmshape.shows import plan_transition
    from swarmshape.model import ScenarioError, read_points_csv

    try:
        source = read_points_csv(str(args.source), "source")
        target = read_points_csv(str(args.target), "target")
        plan = plan_transition(source, target, max_velocity_xy=args.max_velocity_xy,
                               max_velocity_z=args.max_velocity_z, max_acceleration=args.max_accel,
                               max_velocity_z_up=args.max_velocity_z_up)
    except ScenarioError as error:
        for problem in error.problems:
            print(f"swarmshape: plan-transition: {problem}", file=sys.stderr)
        return 2
    except ValueError as error:
        print(f"swarmshape: plan-transition: {error}", file=sys.stderr)
        return 2
    text = json.dumps(plan.to_wire(), allow_nan=False) + "\n"
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
        duration = max(plan.durations_s, default=0.0)
        print(f"plan-transition: {len(plan.mapping)} targets, duration {duration:.2f} s, "
              f"clearance {plan.clearance_m:.2f} m, certified {plan.certified} -> {args.out}")
    return 0
