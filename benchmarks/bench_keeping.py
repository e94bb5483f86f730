"""Every objective at record scale: cold transitions, warm formation keeping, Experiment 1 assembly.

Run:  python benchmarks/bench_keeping.py [--sizes 1000 16000 25000] [--objectives sum sum_squared bottleneck]
      [--cases transition keeping assembly] [--timeout 900]  (prints a Markdown table)
      (pip install -e '.[bench]' for the OR-tools peer)

One table, per objective × size × case, in one run. Each cell runs in a fresh process (after a
small warm-up solve, so numba's cached machine code is loaded) and reports its wall time and the
peak resident memory of that whole process. Every result of ours is checked over all pairs by
``verify_points`` (its time is not counted); every peer's total is compared with ours.

Cases (N drones, N slots):

* ``transition``: a take-off grid on the ground (2.5 m spacing) to a sphere shell (radius
  1.2·sqrt(N) m, centre 200 m up), cold.
* ``keeping``: the drones within ~1 m of the shell's slots (0.5 m per axis); then 20 control steps,
  each moving the formation 2.5 m and the drones with it (2 cm jitter per axis and step): the
  median and the largest of the 20 warm, certified solves (each warm-started from the last).
* ``assembly``: the paper's Experiment 1 geometry at N: a Gaussian cloud (σ = 200 m) around the
  apex of a 3-layer V (100 m spacing, arms N/6 × 100 m long); the first solve is cold, then
  ``--assembly-steps`` control steps: the V translates 10 m (the leader at 200 m/s, a 50 ms
  step), each drone with it and 0.4 m towards its slot (2 cm jitter); each warm solve starts
  from the last. Reported: the cold solve, and the median / largest warm one.

Peers, on the same instances: ``scipy`` — ``scipy.optimize.linear_sum_assignment`` on the dense
matrix (time includes building it; a warm case re-solves each step from scratch, scipy has no
warm start); ``OR-tools`` — ``SimpleLinearSumAssignment`` (cost-scaling push-relabel, integer
costs in units of 1e-6, coarser where its scaling could overflow) on all N² arcs; ``OR-tools,
our graph`` — the same on the final candidate graph of our solve (cold cases). The bottleneck
objective has no peer here. A dense peer runs only up to ``--dense-max`` drones (its N×N
matrix). ``all pairs once`` is the physical floor of a certificate over all pairs: one compiled
pass reading every pair's distance once (``all_pairs_violations``, both cores).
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

    case, solver, objective, n, steps = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
    rng = np.random.default_rng(0)
    shell = sphere_formation(n, radius_m=1.2 * np.sqrt(n)).offsets + [0.0, 0.0, 200.0]
    if case == "transition":
        positions, slots = grid_formation(n, columns=int(np.sqrt(n)), spacing_m=2.5).offsets, shell
    elif case == "keeping":
        positions, slots = shell[rng.permutation(n)] + rng.normal(0.0, 0.5, (n, 3)), shell
    else:  # assembly
        positions, slots = rng.normal(0.0, 200.0, (n, 3)), v_formation(n).offsets

    from swarmshape.assignment import assign, cost_matrix, verify_points
    warm_p = rng.random((1200, 3))  # load compiled code (or compile it)
    for o in ("sum", "sum_squared", "bottleneck"):
        verify_points(warm_p, warm_p + 0.1, assign(warm_p, warm_p + 0.1, objective=o))

    def moved(positions, slots, slot_of, step):
        if case == "keeping":
            shift = np.array([2.5, 0.0, 0.0])
            return positions + shift + step.normal(0.0, 0.02, positions.shape), slots + shift
        shift = np.array([10.0, 0.0, 0.0])
        gap = slots[slot_of] - positions
        towards = gap / np.maximum(np.linalg.norm(gap, axis=1, keepdims=True), 1e-9)
        return positions + shift + 0.4 * towards + step.normal(0.0, 0.02, positions.shape), slots + shift

    def peer_solve(positions, slots):
        if solver == "scipy":
            from scipy.optimize import linear_sum_assignment
            cost = cost_matrix(positions, slots, objective)
            rows, cols = linear_sum_assignment(cost)
            return cols[np.argsort(rows)]
        rows, cols = np.divmod(np.arange(n * n), n)
        return ortools(positions, slots, rows, cols)

    def ortools(positions, slots, rows, cols):
        from ortools.graph.python.linear_sum_assignment import SimpleLinearSumAssignment
        gap = positions[rows] - slots[cols]
        costs = np.einsum("ij,ij->i", gap, gap)
        costs = costs if objective == "sum_squared" else np.sqrt(costs)
        unit = min(1e6, 10.0 ** np.floor(np.log10(2.0**62 / (costs.max() * (n + 1) ** 2))))
        lsa = SimpleLinearSumAssignment()
        lsa.add_arcs_with_cost(rows, cols, np.rint(costs * unit).astype(np.int64))
        if lsa.solve() != lsa.OPTIMAL:
            raise SystemExit("OR-tools: not OPTIMAL")
        return np.array([lsa.right_mate(i) for i in range(n)])

    def total(positions, slots, slot_of):
        d = np.linalg.norm(slots[slot_of] - positions, axis=1)
        return float({"sum": d.sum(), "sum_squared": d @ d}.get(objective, d.max()))

    out = {}
    if solver == "floor":
        from swarmshape.assignment.sparse import all_pairs_violations
        zeros = np.zeros(n)
        all_pairs_violations(positions[:64], slots, zeros[:64], zeros, False, 0.0)
        t = time.perf_counter()
        all_pairs_violations(positions - slots.mean(0), slots - slots.mean(0), zeros, zeros, False, 0.0)
        out["seconds"] = time.perf_counter() - t
    elif solver == "ortools-graph":
        from swarmshape.assignment.sparse import scale
        captured = {}
        real = scale.sparse_solve
        def spy(n_, rows, cols, costs, warm=None, rtol=1e-12):
            captured["graph"] = (rows, cols)
            return real(n_, rows, cols, costs, warm=warm, rtol=rtol)
        scale.sparse_solve = spy
        assign(positions, slots, objective=objective)
        rows, cols = captured["graph"]
        t = time.perf_counter()
        slot_of = ortools(positions, slots, np.asarray(rows), np.asarray(cols))
        out["seconds"] = time.perf_counter() - t
        out["cold_total"] = total(positions, slots, slot_of)
    else:
        step_rng = np.random.default_rng(1)
        t = time.perf_counter()
        if solver == "ours":
            result = assign(positions, slots, objective=objective)
            slot_of = result.slot_of
        else:
            slot_of = peer_solve(positions, slots)
        out["seconds"] = time.perf_counter() - t
        out["cold_total"] = total(positions, slots, slot_of)
        if solver == "ours":
            out["certified"] = bool(verify_points(positions, slots, result))
        warm = []
        for _ in range(steps if case != "transition" else 0):
            positions, slots = moved(positions, slots, slot_of, step_rng)
            t = time.perf_counter()
            if solver == "ours":
                result = assign(positions, slots, objective=objective, warm_start=result)
                slot_of = result.slot_of
            else:
                slot_of = peer_solve(positions, slots)
            warm.append(time.perf_counter() - t)
        if warm:
            out["warm_median"], out["warm_max"] = float(np.median(warm)), float(np.max(warm))
            if solver == "ours":
                out["certified"] = out["certified"] and bool(verify_points(positions, slots, result))
        out["total"] = total(positions, slots, slot_of)
    out["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))
""")


def measure(case, solver, objective, n, steps, timeout):
    try:
        done = subprocess.run([sys.executable, "-c", CHILD, case, solver, objective, str(n), str(steps)],
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"> {timeout:g} s"}
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def seconds(value):
    return f"{value * 1e3:.1f} ms" if value < 1.0 else f"{value:.2f} s"


def cell(out, ours, case, warm_only=False):
    """A table cell: time (warm cases: median and largest warm solve), memory, and the ratio to ours."""
    if out is None:
        return "—"
    if "error" in out:
        return out["error"]
    if case == "transition" or "warm_median" not in out:
        text = seconds(out["seconds"])
        base = ours.get("seconds") if ours else None
        value = out["seconds"]
    else:
        text = f"{seconds(out['warm_median'])} (max {seconds(out['warm_max'])})"
        if case == "assembly" and not warm_only:
            text = f"cold {seconds(out['seconds'])}; warm {text}"
        base, value = (ours or {}).get("warm_median"), out["warm_median"]
    if "peak_mb" in out:
        text += f", {out['peak_mb']:.0f} MB"
    if ours is not out and base:
        text += f" ({value / base:.1f}×)"
        key = "total" if "total" in out else "cold_total"
        if key in out and key in ours and abs(out[key] - ours[key]) > 1e-6 * max(1.0, abs(ours[key])):
            text += f", total {out[key] - ours[key]:+.3g}"
    if out.get("certified") is False:
        text += " NOT CERTIFIED"
    return text


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 16000, 25000])
    parser.add_argument("--objectives", nargs="+", default=["sum", "sum_squared", "bottleneck"])
    parser.add_argument("--cases", nargs="+", default=["transition", "keeping", "assembly"])
    parser.add_argument("--keeping-steps", type=int, default=20)
    parser.add_argument("--assembly-steps", type=int, default=5)
    parser.add_argument("--timeout", type=float, default=900.0, help="limit per cell, s")
    parser.add_argument("--dense-max", type=int, default=5000, help="largest N given to the dense peers")
    args = parser.parse_args(argv)
    header = ("| objective | N | case | ours (sparse, certified) | scipy dense | OR-tools, all N² arcs "
              "| OR-tools, our final graph | all pairs once |")
    print(header)
    print("|" + "---|" * 8, flush=True)
    for objective in args.objectives:
        for n in args.sizes:
            for case in args.cases:
                steps = {"transition": 0, "keeping": args.keeping_steps, "assembly": args.assembly_steps}[case]
                ours = measure(case, "ours", objective, n, steps, args.timeout)
                dense = n <= args.dense_max and objective != "bottleneck"
                scipy = measure(case, "scipy", objective, n, steps, args.timeout) if dense else None
                ortools = measure(case, "ortools", objective, n, steps, args.timeout) if dense else None
                graph = None
                if objective != "bottleneck" and case != "keeping":
                    graph = measure(case, "ortools-graph", objective, n, 0, args.timeout)
                floor = measure(case, "floor", objective, n, 0, args.timeout)
                row = [objective, f"{n:,}", case, cell(ours, ours, case), cell(scipy, ours, case),
                       cell(ortools, ours, case), cell(graph, ours, "transition"),
                       seconds(floor["seconds"]) if "seconds" in floor else floor.get("error", "—")]
                print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
