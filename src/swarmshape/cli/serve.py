"""``swarmshape serve`` and ``swarmshape plan-transition``: the planning server and its CLI twin."""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["add_parsers", "run_serve", "run_plan_transition"]


def add_parsers(sub) -> None:
    serve = sub.add_parser("serve", help="the server for Skybrush Studio for Blender (match-points, plan-transition, "
                                          "plan-takeoff, decompose, plan-landing, plan-smart-rth, render, SVG)")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default loopback only; any other "
                                                           "address needs --api-key-file or --no-auth)")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--api-key-file", type=Path, default=None,
                       help="accepted X-Skybrush-API-Key values, one per line (# comments); re-read on SIGHUP")
    serve.add_argument("--no-auth", action="store_true", help="serve beyond loopback without keys (a warning)")
    serve.add_argument("--workers", type=int, default=None, help="worker processes (default: the cores)")
    serve.add_argument("--threads-per-worker", type=int, default=None,
                       help="threads of each worker's compiled kernels (default: the cores // workers, at least 1)")
    serve.add_argument("--queue", type=int, default=None,
                       help="requests that may wait for a worker (default: twice the workers); beyond: busy")
    serve.add_argument("--max-seconds", type=float, default=600.0,
                       help="time budget per request, s (default 600); past it the worker is ended")
    serve.add_argument("--max-memory-mb", type=int, default=4096,
                       help="address-space bound per worker process, MB (default 4096; 0: none)")
    serve.add_argument("--log-json", action="store_true", help="the per-request log on stderr as JSON lines")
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


def _loopback(host: str) -> bool:
    import ipaddress

    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def serve_problem(args) -> str | None:
    """The one-line reason ``args`` cannot be served, or None (nothing is bound or read beyond the key file)."""
    if not 0 < args.port < 65536:
        return f"--port: must be 1-65535, got {args.port}"
    if args.workers is not None and args.workers < 1:
        return f"--workers: must be 1 or more, got {args.workers}"
    if args.threads_per_worker is not None and not 1 <= args.threads_per_worker <= 1024:
        return f"--threads-per-worker: must be 1-1024, got {args.threads_per_worker}"
    if args.queue is not None and args.queue < 0:
        return f"--queue: must be 0 or more, got {args.queue}"
    if not args.max_seconds > 0:
        return f"--max-seconds: must be positive, got {args.max_seconds}"
    if args.max_memory_mb < 0:
        return f"--max-memory-mb: must be 0 (none) or more, got {args.max_memory_mb}"
    if args.api_key_file is None and not args.no_auth and not _loopback(args.host):
        return (f"--host {args.host}: serving beyond loopback needs API keys: --api-key-file PATH (one key per line; "
                "Skybrush Studio sends it as its API key), or --no-auth to serve anyone who can reach the port")
    return None


def run_serve(args) -> int:
    problem = serve_problem(args)
    if problem is not None:
        print(f"swarmshape: serve: {problem}", file=sys.stderr)
        return 2
    from swarmshape.serve import KeyFileError, run_server
    from swarmshape.serve import ApiKeys

    keys = None
    if args.api_key_file is not None:
        try:
            keys = ApiKeys(args.api_key_file)
        except KeyFileError as error:
            print(f"swarmshape: serve: --api-key-file: {error}", file=sys.stderr)
            return 2
    elif not _loopback(args.host):
        print(f"swarmshape serve: WARNING: --no-auth: anyone who can reach {args.host}:{args.port} can use this "
              "server", file=sys.stderr)

    def ready(pool):
        print(f"swarmshape serve: http://{args.host}:{args.port}/api/v1 (Skybrush Studio: set the server URL to "
              f"this); {pool.workers} workers × {pool.threads} threads, queue {pool.queue_size}, "
              f"{pool.max_seconds:g} s per request, "
              f"{args.max_memory_mb or 'unbounded'} MB per worker"
              + (f", {len(keys.keys)} API keys" if keys is not None else ", no API key"), flush=True)

    try:
        run_server(args.host, args.port, keys=keys, workers=args.workers, queue=args.queue,
                   max_seconds=args.max_seconds, memory_mb=args.max_memory_mb or None, log_json=args.log_json,
                   on_ready=ready, threads_per_worker=args.threads_per_worker)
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
