"""`swarmshape serve` under the plugin's requests: latency at 100 to 25,000 drones, the plan-* operations, and load.

Run:  python benchmarks/bench_serve.py [--sizes 100 1000 16000 25000] [--repeats 5] [--plan-size 16000]
                                       [--clients 4] [--requests 40]
      python benchmarks/bench_serve.py --load [--load-clients 8] [--load-requests 25]
                                       [--load-sizes 1000 2000 3000 5000] [--load-workers 1 2]
                                       [--load-threads T]

Starts ``swarmshape serve`` as its own process on a free loopback port and calls it as Skybrush
Studio for Blender does (gzip-compressed JSON POSTs with urllib). Point sets are show-like: a
take-off grid (3 m spacing) to a sphere shell in the sky. Reported per endpoint and size: p50 and
p95 latency over ``--repeats`` requests, with the server's peak resident memory (VmHWM) at the
end (from 16,000 drones the repeats are fewer, each with a new random order of the grid, so no
two requests are the same). Then each plan-* operation at ``--plan-size`` drones, one request each:
``plan-takeoff`` and ``decompose`` on a take-off grid 2 m apart under a 3 m safety distance (the
king's graph: 4 layers), ``plan-landing`` from a sphere shell over the grid (columns of drones
closer than 3 m horizontally), ``plan-smart-rth`` from the sphere to the grid 3 m apart (drone ``i``
of the sphere to home ``i`` of the grid, in the formations' own order; with it the library's own
planning time in this process on one thread, as a serve worker runs it, first and second call, so
that what HTTP, JSON and the worker add is seen). Then throughput of
``--requests`` 1,000-drone ``match-points`` calls from ``--clients`` concurrent clients, and a check
that the server still answers correctly after bad requests.

``--load`` (issue 19) instead starts ``swarmshape serve --workers W`` for each ``--load-workers``
and sends ``--load-clients`` concurrent clients × ``--load-requests`` requests each, alternating a
``plan-transition`` (a size from ``--load-sizes``, random points, six distinct problems) and a
``queries/version``; it reports the small requests' p50/p95 latency while the plans run, the
throughput (requests/s) and its ratio to the first worker count, the peak resident memory of the
server and its workers together (the sum of each process's VmHWM), and whether every plan answer
equals the library's sequential answer. ``--load-threads T`` starts each server with
``--threads-per-worker T`` (default: the server's, the cores shared out among the workers, so one
worker alone already runs its kernels on every core; with ``T = 1`` the workers are compared at
equal threads). The issue asks for 1,000–20,000-point plans; on a loaded
2-core machine a 20,000-point plan takes ~10 s of CPU, so the default sizes stop at 5,000 (pass
``--load-sizes 1000 5000 20000`` for the full range).
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from swarmshape.model.formations import grid_formation, sphere_formation


def post(root, path, data, timeout=600):
    body = gzip.compress(json.dumps(data).encode())
    request = urllib.request.Request(root + path, data=body, method="POST",
                                     headers={"Content-Type": "application/json", "Content-Encoding": "gzip"})
    try:
        with urllib.request.urlopen(request, timeout=timeout) as response:
            return response.status, json.load(response)
    except urllib.error.HTTPError as error:
        return error.status, json.loads(error.read().decode())


def points(n, seed=0):
    rng = np.random.default_rng(seed)
    source = grid_formation(n, columns=int(math.sqrt(n)), spacing_m=3.0).offsets[rng.permutation(n)]
    target = sphere_formation(n, radius_m=max(10.0, 1.5 * math.sqrt(n))).offsets + [0.0, 0.0, 60.0]
    return source.tolist(), target.tolist()


def plan_requests(n):
    """The plan-* requests at ``n`` drones, as the plugin builds them (see the module docstring)."""
    columns = int(math.ceil(math.sqrt(n)))
    tight = grid_formation(n, columns=columns, spacing_m=2.0).offsets.tolist()
    home = grid_formation(n, columns=columns, spacing_m=3.0).offsets + [0.0, 0.0, 10.0]
    radius = max(15.0, 1.2 * math.sqrt(n))
    sky = sphere_formation(n, radius_m=radius).offsets + [0.0, 0.0, 60.0 + radius]
    return [("plan-takeoff", {"version": 1, "min_distance": 3.0, "points": tight}),
            ("decompose", {"version": 1, "method": "balanced", "min_distance": 3.0, "points": tight}),
            ("plan-landing", {"version": 1, "points": sky.tolist(), "min_distance": 3.0, "velocity": 1.0,
                              "target_altitude": 0.0, "spindown_time": 5.0}),
            ("plan-smart-rth", {"version": 1, "source": sky.tolist(), "target": home.tolist(),
                                "max_velocity_xy": 8.0, "max_velocity_z": 3.0, "max_acceleration": 4.0,
                                "min_distance": 3.0, "rth_model": "straight_line_with_neck"})]


def describe(endpoint, answer):
    if "groups" in answer:
        return (f"{answer['num_groups']} groups (lower bound {answer['lower_bound']}, minimal {answer['minimal']})"
                + (f", downwash {answer['downwash']:.0f}" if "downwash" in answer else ""))
    if "inner_points" in answer:
        return (f"last arrival {answer['total_duration']:.1f} s, clearance {answer['clearance']:.3f} m, "
                f"{sum(map(len, answer['inner_points'])):,} inner points")
    return f"last landing {answer['total_duration']:.1f} s"


def rth_library_note(request):
    """``plan_smart_rth`` on the request's points in this process, one thread (a serve worker's), twice."""
    import numba

    from swarmshape.shows import plan_smart_rth

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    walls = []
    try:
        for _ in range(2):
            start = time.perf_counter()
            plan_smart_rth(request["source"], request["target"], max_velocity_xy_mps=request["max_velocity_xy"],
                           max_velocity_z_mps=request["max_velocity_z"],
                           max_acceleration_mps2=request["max_acceleration"], min_distance_m=request["min_distance"])
            walls.append(time.perf_counter() - start)
    finally:
        numba.set_num_threads(threads)
    return f"; library {walls[0]:.2f} s first, {walls[1]:.2f} s second (1 thread, in the benchmark's process)"


def peak_mb(pid):
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def start_server(extra):
    """``swarmshape serve`` on a free loopback port with ``extra`` options, once it answers: (process, API root)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "swarmshape.cli", "serve", "--port", str(port), *extra],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    root = f"http://127.0.0.1:{port}/api/v1/"
    deadline = time.time() + 120
    while time.time() < deadline:
        try:
            urllib.request.urlopen(root + "queries/version", timeout=2).close()
            break
        except OSError:
            time.sleep(0.3)
    return server, root


def process_tree_peak_mb(pid):
    """Sum of VmHWM over ``pid`` and its descendants, MB."""
    total, stack = 0.0, [pid]
    while stack:
        current = stack.pop()
        try:
            total += peak_mb(current)
            with open(f"/proc/{current}/task/{current}/children") as children:
                stack += [int(c) for c in children.read().split()]
        except OSError:
            continue
    return total


def load_run(args):
    from swarmshape.shows import plan_transition

    limits = {"max_velocity_xy": 8.0, "max_velocity_z": 3.0, "max_acceleration": 4.0,
              "transition_method": "const_jerk", "matching_method": "optimal"}
    problems = []
    for k in range(6):
        n = args.load_sizes[k % len(args.load_sizes)]
        rng = np.random.default_rng(100 + k)
        source, target = rng.uniform(0, 4 * math.sqrt(n) * 3, (n, 3)), rng.uniform(0, 4 * math.sqrt(n) * 3, (n, 3))
        target[:, 2] += 60.0
        problems.append({"version": 1, "source": source.tolist(), "target": target.tolist(), **limits})
    sequential = []
    for problem in problems:
        plan = plan_transition(np.array(problem["source"]), np.array(problem["target"]), max_velocity_xy=8.0,
                               max_velocity_z=3.0, max_acceleration=4.0)
        sequential.append((plan.mapping, plan.durations_s))
    print(f"load: {args.load_clients} clients x {args.load_requests} requests, half plan-transition of "
          f"{', '.join(map(str, args.load_sizes))} points, half queries/version")
    print(f"{'workers':>7} {'wall s':>8} {'req/s':>7} {'speed-up':>8} {'small p50 ms':>12} {'small p95 ms':>12} "
          f"{'plan p50 s':>10} {'peak MB (all)':>13}  answers equal")
    base = None
    for workers in args.load_workers:
        threads = [] if args.load_threads is None else ["--threads-per-worker", str(args.load_threads)]
        server, root = start_server(["--workers", str(workers), "--queue", str(4 * args.load_clients)] + threads)
        try:
            plans_running = [0]

            def client(c):
                small, plans, same = [], [], True
                for r in range(args.load_requests):
                    if (r + c) % 2:
                        begin = time.perf_counter()
                        busy = plans_running[0] > 0
                        urllib.request.urlopen(root + "queries/version", timeout=60).close()
                        if busy:
                            small.append(time.perf_counter() - begin)
                    else:
                        k = (c * args.load_requests + r) % len(problems)
                        plans_running[0] += 1
                        begin = time.perf_counter()
                        status, answer = post(root, "operations/plan-transition", problems[k])
                        plans.append(time.perf_counter() - begin)
                        plans_running[0] -= 1
                        same &= status == 200 and (answer["mapping"], answer["durations"]) == sequential[k]
                return small, plans, same

            begin = time.perf_counter()
            with ThreadPoolExecutor(args.load_clients) as pool:
                results = list(pool.map(client, range(args.load_clients)))
            wall = time.perf_counter() - begin
            small = [x for r in results for x in r[0]]
            plans = [x for r in results for x in r[1]]
            rate = args.load_clients * args.load_requests / wall
            base = base or rate
            p50, p95 = (np.percentile(small, [50, 95]) * 1000) if small else (float("nan"),) * 2
            print(f"{workers:>7} {wall:8.1f} {rate:7.2f} {rate / base:8.2f} {p50:12.1f} {p95:12.1f} "
                  f"{np.median(plans):10.2f} {process_tree_peak_mb(server.pid):13.0f}  "
                  f"{all(r[2] for r in results)}", flush=True)
        finally:
            server.terminate()
            server.wait(20)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 16000, 25000])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--plan-size", type=int, default=16000)
    parser.add_argument("--clients", type=int, default=4)
    parser.add_argument("--requests", type=int, default=40)
    parser.add_argument("--load", action="store_true", help="only the load run of issue 19 (module docstring)")
    parser.add_argument("--load-clients", type=int, default=8)
    parser.add_argument("--load-requests", type=int, default=25)
    parser.add_argument("--load-sizes", type=int, nargs="+", default=[1000, 2000, 3000, 5000])
    parser.add_argument("--load-workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--load-threads", type=int, default=None, help="--threads-per-worker of each server")
    args = parser.parse_args(argv)
    if args.load:
        return load_run(args)
    server, root = start_server([])
    try:
        limits = {"max_velocity_xy": 8.0, "max_velocity_z": 3.0, "max_acceleration": 4.0,
                  "transition_method": "const_jerk", "matching_method": "optimal"}
        print(f"{'endpoint':<16} {'N':>6} {'p50 s':>8} {'p95 s':>8} {'server peak MB':>15}  answer")
        for n in args.sizes:
            for endpoint, extra in (("match-points", {}), ("plan-transition", limits)):
                if n > 16000 and endpoint == "match-points":
                    continue
                times, answer = [], None
                for repeat in range(args.repeats if n < 16000 else max(2, args.repeats // 2)):
                    source, target = points(n, seed=repeat)
                    start = time.perf_counter()
                    status, answer = post(root, f"operations/{endpoint}", {"version": 1, "source": source,
                                                                          "target": target, **extra})
                    times.append(time.perf_counter() - start)
                    assert status == 200, answer
                p50, p95 = np.percentile(times, [50, 95])
                note = f"clearance {answer['clearance']:.2f} m, certified {answer['certified']}"
                if endpoint == "plan-transition":
                    note += f", duration {answer['durations'][0]:.1f} s"
                print(f"{endpoint:<16} {n:>6} {p50:8.3f} {p95:8.3f} {peak_mb(server.pid):15.0f}  {note}", flush=True)
        print(f"\n{'endpoint':<16} {'N':>6} {'wall s':>8} {'server peak MB':>15}  answer")
        for endpoint, request in plan_requests(args.plan_size):
            start = time.perf_counter()
            status, answer = post(root, f"operations/{endpoint}", request)
            wall = time.perf_counter() - start
            note = describe(endpoint, answer) if status == 200 else f"status {status}: {answer['detail']}"
            if endpoint == "plan-smart-rth":
                note += rth_library_note(request)
            print(f"{endpoint:<16} {args.plan_size:>6} {wall:8.2f} {peak_mb(server.pid):15.0f}  {note}", flush=True)
        source, target = points(1000, seed=1)
        expected = post(root, "operations/match-points", {"version": 1, "source": source, "target": target})[1]
        bad = [post(root, "operations/match-points", {"version": 1, "source": [[0, 0]], "target": [[0, 0, 0]]}),
               post(root, "operations/render", {})]
        start = time.perf_counter()
        with ThreadPoolExecutor(args.clients) as pool:
            answers = list(pool.map(lambda _: post(root, "operations/match-points",
                                                   {"version": 1, "source": source, "target": target}),
                                    range(args.requests)))
        wall = time.perf_counter() - start
        same = all(status == 200 and a["mapping"] == expected["mapping"] for status, a in answers)
        print(f"\nload: {args.requests} match-points requests of 1000 drones from {args.clients} clients in "
              f"{wall:.2f} s = {args.requests / wall:.2f} requests/s; all answers identical: {same}; "
              f"bad requests answered {[b[0] for b in bad]}; server peak {peak_mb(server.pid):.0f} MB")
    finally:
        server.terminate()
        server.wait(10)


if __name__ == "__main__":
    main()
