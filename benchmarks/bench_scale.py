"""Assignment at show scale: the sparse certified solver against the dense one and scipy.

Run:  python benchmarks/bench_scale.py [--sizes 2000 4000 16000] [--only show bottleneck ...] [--timeout 300]
      [--sparse-peer-timeout 60]   (pip install -e '.[bench]' for the OR-tools peer)

Each measurement runs in a fresh process (after a small warm-up solve there, so numba's cached
machine code is loaded) and reports its wall time and the peak resident memory of that whole
process (``ru_maxrss``, MB). Every sparse result is checked over all pairs with
``verify_points``; peers get the same instance and their totals are compared with ours.

Instances (N drones, N slots):

* ``show``: a take-off grid on the ground (2.5 m spacing) to a sphere shell (radius grows with
  sqrt(N), centre 200 m up), objective ``sum_squared`` (CAPT), cold.
* ``keeping``: 16,000 drones within ~0.5 m of a sphere's slots; the slots then move 0.5 m (one
  control step) and the drones a few cm, 30 times; median of the 30 warm, certified solves.
* ``show-lost``: the same with 50 drones missing (N - 50 drones, N slots: a rectangular problem).
* ``bottleneck``: the ``show`` instance, objective ``bottleneck`` (least longest move, then least
  total), cold.
* ``keeping-lost``: ``keeping`` with 50 drones missing (50 empty slots).
* ``exp1``: the paper's Experiment 1 geometry (Gaussian cloud, sigma = 200 m * sqrt(N / 120), to
  a 3-layer V), objective ``sum``, cold.

Peers: ``dense`` is ``assign`` with the sparse path switched off (the N×N matrix);
``scipy`` is ``scipy.optimize.linear_sum_assignment`` on the same dense matrix (time includes
building it); ``scipy-sparse`` is ``scipy.sparse.csgraph.min_weight_full_bipartite_matching`` on
our final candidate graph (known to hang on some float graphs: it gets the same time limit);
``ortools-sparse`` / ``ortools-dense`` are OR-tools' ``SimpleLinearSumAssignment`` (cost-scaling
push-relabel; integer costs only, so costs are given in micrometres, or m·um for squared costs,
rounded — its matching is then scored in floating point like ours) on our final graph and on all
N² arcs. A peer that does not finish within ``--timeout`` seconds is reported as such.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import textwrap

CHILD = textwrap.dedent("""
    import json, resource, sys, time
    import numpy as np
    from swarmshape.model.formations import grid_formation, sphere_formation, v_formation

    kind, solver, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rng = np.random.default_rng(0)
    LOST = 50  # drones missing from the "-lost" instances: N - 50 drones, N slots
    objective = "sum_squared"
    if kind in ("show", "show-lost", "bottleneck"):
        positions = grid_formation(n, columns=int(np.sqrt(n)), spacing_m=2.5).offsets
        slots = sphere_formation(n, radius_m=1.2 * np.sqrt(n)).offsets + [0.0, 0.0, 200.0]
        objective = "bottleneck" if kind == "bottleneck" else objective
    elif kind == "exp1":
        positions = rng.normal(0.0, 200.0 * np.sqrt(n / 120), (n, 3))
        slots = v_formation(n).offsets
        objective = "sum"
    else:  # keeping, keeping-lost
        slots = sphere_formation(n, radius_m=1.2 * np.sqrt(n)).offsets + [0.0, 0.0, 200.0]
        positions = slots[rng.permutation(n)] + rng.normal(0.0, 0.5, (n, 3))
    if kind.endswith("-lost"):
        positions = positions[np.sort(rng.permutation(n)[: n - LOST])]

    import swarmshape.assignment.api as api
    from swarmshape.assignment import assign, cost_matrix, verify_points
    warm_p, warm_s = rng.random((1200, 3)), rng.random((1200, 3))  # load compiled code (or compile it)
    verify_points(warm_p, warm_s, assign(warm_p, warm_s, objective=objective))
    assign(rng.random((50, 3)), rng.random((50, 3)), objective=objective)
    out = {}
    start = time.perf_counter()
    if solver == "sparse" and kind.startswith("keeping"):
        previous = assign(positions, slots, objective=objective)
        times = []
        for step in range(30):
            slots = slots + [0.5, 0.0, 0.0]
            positions = positions + [0.5, 0.0, 0.0] + rng.normal(0.0, 0.02, positions.shape)
            t = time.perf_counter()
            previous = assign(positions, slots, objective=objective, warm_start=previous)
            times.append(time.perf_counter() - t)
            assert previous.method == "sparse"
        out["seconds"] = float(np.median(times))
        out["max_seconds"] = float(np.max(times))
        out["augmented"] = int(previous.n_reaugmented)
        result = previous
        out["certified"] = bool(verify_points(positions, slots, result))
        out["total"] = result.cost
    elif solver in ("sparse", "dense"):
        if solver == "dense":
            api.SPARSE_MIN_DRONES = 10**12
        result = assign(positions, slots, objective=objective)
        out["seconds"] = time.perf_counter() - start
        out["total"] = result.cost
        if solver == "sparse":
            t = time.perf_counter()
            out["certified"] = bool(verify_points(positions, slots, result))
            out["verify_seconds"] = time.perf_counter() - t
    elif solver == "scipy":
        from scipy.optimize import linear_sum_assignment
        cost = cost_matrix(positions, slots, objective)
        rows, cols = linear_sum_assignment(cost)
        out["seconds"] = time.perf_counter() - start
        out["total"] = float(cost[rows, cols].sum())
    elif solver in ("scipy-sparse", "ortools-sparse", "ortools-dense"):
        if solver.endswith("sparse"):  # our final candidate graph (square instances)
            from swarmshape.assignment.sparse import scale
            from swarmshape.assignment import Objective
            captured = {}
            real = scale.sparse_solve
            def spy(n_, rows, cols, costs, warm=None, rtol=1e-12):
                captured["graph"] = (rows, cols, costs)
                return real(n_, rows, cols, costs, warm=warm, rtol=rtol)
            scale.sparse_solve = spy
            scale.solve_geometric(positions, slots, Objective.parse(objective))
            rows, cols, _ = captured["graph"]
        else:
            rows, cols = np.divmod(np.arange(n * n), n)
        gap = positions[rows] - slots[cols]
        costs = np.einsum("ij,ij->i", gap, gap)
        costs = costs if objective == "sum_squared" else np.sqrt(costs)
        start = time.perf_counter()
        if solver == "scipy-sparse":
            import scipy.sparse as sp
            from scipy.sparse.csgraph import min_weight_full_bipartite_matching
            graph = sp.csr_matrix((costs + 1e-300, (rows, cols)), shape=(n, n))
            r, c = min_weight_full_bipartite_matching(graph)
        else:  # OR-tools takes integer costs only: units of 1e-6 (m or m²) or, where that could
            # overflow its cost scaling (cost * (n + 1)² must fit in 63 bits), the finest power of ten that fits
            from ortools.graph.python.linear_sum_assignment import SimpleLinearSumAssignment
            unit = min(1e6, 10.0 ** np.floor(np.log10(2.0**62 / (costs.max() * (n + 1) ** 2))))
            out["integer_unit"] = 1.0 / unit
            solver_ = SimpleLinearSumAssignment()
            solver_.add_arcs_with_cost(rows, cols, np.rint(costs * unit).astype(np.int64))
            status = solver_.solve()
            if status != solver_.OPTIMAL:
                raise SystemExit(f"OR-tools: status {status} (not OPTIMAL)")
            r, c = np.arange(n), np.array([solver_.right_mate(i) for i in range(n)])
        out["seconds"] = time.perf_counter() - start
        gap = positions[r] - slots[c]
        moved = np.einsum("ij,ij->i", gap, gap)
        out["total"] = float(moved.sum() if objective == "sum_squared" else np.sqrt(moved).sum())
    out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))
""")


def measure(kind, solver, n, timeout):
    try:
        done = subprocess.run([sys.executable, "-c", CHILD, kind, solver, str(n)], capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"did not finish in {timeout:g} s"}
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 4000, 16000])
    parser.add_argument("--exp1-sizes", type=int, nargs="+", default=[2000, 5000, 16000])
    parser.add_argument("--lost-sizes", type=int, nargs="+", default=[4000, 16000],
                        help="sizes of the rectangular instances (N - 50 drones, N slots)")
    parser.add_argument("--bottleneck-sizes", type=int, nargs="+", default=[2000, 4000, 16000])
    parser.add_argument("--timeout", type=float, default=300.0, help="limit for ours and the dense peers, s")
    parser.add_argument("--sparse-peer-timeout", type=float, default=60.0,
                        help="limit for scipy's min_weight_full_bipartite_matching, s")
    parser.add_argument("--dense-max", type=int, default=5000, help="largest N given to the dense peers")
    parser.add_argument("--only", nargs="+", help="run only these instances (show, show-lost, bottleneck, exp1, "
                                                  "keeping, keeping-lost)")
    args = parser.parse_args(argv)
    print(f"{'instance':<12} {'N':>6} {'solver':<14} {'seconds':>9} {'x ours':>7} {'peak MB':>8}  note", flush=True)
    plan = ([("show", n) for n in args.sizes] + [("show-lost", n) for n in args.lost_sizes]
            + [("bottleneck", n) for n in args.bottleneck_sizes] + [("exp1", n) for n in args.exp1_sizes]
            + [("keeping", 16000), ("keeping-lost", 16000)])
    for kind, n in plan:
        if args.only and kind not in args.only:
            continue
        ours = measure(kind, "sparse", n, args.timeout)
        rows = [("sparse (ours)", ours)]
        peers = []
        if kind in ("show", "exp1"):
            peers = ["scipy-sparse", "ortools-sparse"] + (["dense", "scipy", "ortools-dense"] if n <= args.dense_max else [])
        elif kind == "show-lost" and n <= args.dense_max:
            peers = ["dense", "scipy"]
        elif kind == "bottleneck" and n <= args.dense_max:
            peers = ["dense"]
        rows += [(peer, measure(kind, peer, n, args.sparse_peer_timeout if peer == "scipy-sparse" else args.timeout))
                 for peer in peers]
        for name, out in rows:
            if "error" in out:
                print(f"{kind:<12} {n:>6} {name:<14} {'-':>9} {'-':>7} {'-':>8}  {out['error']}", flush=True)
                continue
            ratio = out["seconds"] / ours["seconds"] if "seconds" in ours else float("nan")
            note = []
            if "certified" in out:
                note.append("certified optimal over all pairs" if out["certified"] else "NOT CERTIFIED")
            if "verify_seconds" in out:
                note.append(f"verify_points {out['verify_seconds']:.2f} s")
            if "max_seconds" in out:
                note.append(f"median of 30 warm solves, max {out['max_seconds'] * 1e3:.0f} ms")
            if "integer_unit" in out:
                note.append(f"integer costs in units of {out['integer_unit']:g}")
            if name != "sparse (ours)" and "total" in ours:
                excess = out["total"] - ours["total"]
                note.append("same total" if abs(excess) <= 1e-9 * max(1.0, abs(ours["total"])) else f"total {excess:+.6g}")
            print(f"{kind:<12} {n:>6} {name:<14} {out['seconds']:9.3f} {ratio:7.2f} {out['peak_mb']:8.0f}  "
                  + "; ".join(note), flush=True)


if __name__ == "__main__":
    main()
