"""Assignment solvers side by side: ours (cold, warm) vs scipy, lap.lapjv and munkres.

Run:  python benchmarks/bench_assignment.py [--sizes 120 500 1000 2000] [--instances 5] [--repeats 1]
(peers: pip install -e '.[bench]').

Every solver gets the same matrices in one process. For each cell (size, kind) ``--instances``
independent matrices are drawn; on each, every solver's time is the median of ``--repeats`` runs
and its ratio to scipy on *that* matrix is taken. The table shows scipy's median time over the
instances and, per solver, the median ratio with its spread (min–max over the instances). Every
peer's total is checked against the optimum on every instance and a suboptimal answer is counted
and left out of the ratios instead of being timed as if it were correct.

Cost kinds: ``euclidean`` and ``squared`` — distances (m, m^2) from a Gaussian cloud
(sigma = 200 m, the paper's Experiment 1) to a 3-layer V (60 deg, 50 m layers, 100 m spacing);
``uniform`` — U(0, 1). Warm starts: the slots then move 20 m and each drone up to 2 m (uniform:
every entry grows by U(0, 0.01)); "ours warm" is the solver alone on the given matrix, starting
from the previous matching and duals; "assign warm" is the whole ``assign(positions, slots,
warm_start=previous)`` call, building the cost matrix included (for squared costs it solves the
translation-invariant centred form, see ``swarmshape.assignment.costs.centred_terms``).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np
from scipy.optimize import linear_sum_assignment as scipy_lsa

from swarmshape.assignment.dense import km
from swarmshape.assignment import assign, cost_matrix, linear_sum_assignment
from swarmshape.model.formations import v_formation

try:
    import lap
except ImportError:  # optional peer
    lap = None
try:
    from munkres import Munkres
except ImportError:
    Munkres = None

SOLVERS = ["scipy", "ours cold", "ours warm", "assign warm", "lap.lapjv", "munkres"]
MUNKRES_MAX_N = 120  # pure Python: finishes in seconds only up to here
LAP_LARGE = 1e6  # lap 0.5.13 mishandles costs above its internal LARGE: scale below it


def make_instances(n, kind, rng):
    """(matrix before, matrix after, geometry after or None, assign() result before or None)."""
    if kind == "uniform":
        before = rng.random((n, n))
        after = before + rng.random((n, n)) * 0.01
        return before, after, None, None
    positions = rng.normal(0.0, 200.0, (n, 3))
    slots = v_formation(n).offsets
    moved_slots = slots + np.array([20.0, 0.0, 0.0])
    step = rng.normal(size=(n, 3))
    step *= (rng.random(n) * 2.0 / np.linalg.norm(step, axis=1))[:, None]
    moved_positions = positions + step
    objective = "sum" if kind == "euclidean" else "sum_squared"
    return (cost_matrix(positions, slots, objective), cost_matrix(moved_positions, moved_slots, objective),
            (moved_positions, moved_slots, objective), assign(positions, slots, objective=objective))


def timed(function, repeats):
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def total(cost, cols):
    return float(cost[np.arange(cost.shape[0]), cols].sum())


def run_peers(cost, before, geometry, previous, repeats, n):
    """{solver: (seconds or None, total)} for one matrix."""
    out = {}
    out["scipy"] = timed(lambda: scipy_lsa(cost)[1], repeats)
    out["ours cold"] = timed(lambda: linear_sum_assignment(cost)[1], repeats)
    cols0, _, v0 = km.solve_cold(before)
    out["ours warm"] = timed(lambda: km.solve_warm(cost, cols0, v0)[0], repeats)
    if geometry is not None:
        positions, slots, objective = geometry
        out["assign warm"] = timed(lambda: assign(positions, slots, objective=objective, warm_start=previous).slot_of,
                                   repeats)
    if lap is not None:
        scale = LAP_LARGE / 10 / max(cost.max(), 1e-300)
        scaled = cost * scale if cost.max() * 1.0 > LAP_LARGE / 10 else cost
        out["lap.lapjv"] = timed(lambda: lap.lapjv(scaled, extend_cost=True)[1], repeats)
    if Munkres is not None and n <= MUNKRES_MAX_N:
        listed = cost.tolist()
        out["munkres"] = timed(lambda: np.array([c for _, c in sorted(Munkres().compute(listed))]), 1)
    return {name: (seconds, total(cost, cols)) for name, (seconds, cols) in out.items()}


def compile_times():
    """Seconds for the first call in a fresh process: with an empty numba cache, then cached."""
    code = textwrap.dedent("""
        import time, numpy as np
        t = time.perf_counter()
        from swarmshape.assignment import linear_sum_assignment
        linear_sum_assignment(np.random.default_rng(0).random((5, 5)))
        print(time.perf_counter() - t)
    """)
    with tempfile.TemporaryDirectory() as cache:
        env = {"NUMBA_CACHE_DIR": cache}
        import os
        env = {**os.environ, **env}
        first = float(subprocess.check_output([sys.executable, "-c", code], env=env, text=True))
        second = float(subprocess.check_output([sys.executable, "-c", code], env=env, text=True))
    return first, second


def cell(n, kind, rng, instances, repeats):
    """{solver: list of ratios to scipy}, scipy's seconds per instance, {solver: suboptimal count}."""
    ratios, scipy_seconds, suboptimal = {}, [], {}
    for _ in range(instances):
        before, after, geometry, previous = make_instances(n, kind, rng)
        results = run_peers(after, before, geometry, previous, repeats, n)
        optimum, scipy_s = results["scipy"][1], results["scipy"][0]
        scipy_seconds.append(scipy_s)
        for name, (seconds, value) in results.items():
            ok = value - optimum <= 1e-9 * max(1.0, abs(optimum))
            if ok:
                ratios.setdefault(name, []).append(seconds / scipy_s)
            else:
                suboptimal[name] = suboptimal.get(name, 0) + 1
    return ratios, scipy_seconds, suboptimal


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[120, 500, 1000, 2000])
    parser.add_argument("--kinds", nargs="+", default=["euclidean", "squared", "uniform"])
    parser.add_argument("--instances", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    linear_sum_assignment(np.eye(3))  # compile outside the timings
    km.solve_warm(np.eye(3), np.arange(3), np.zeros(3))
    print(f"{args.instances} instances per cell, median of {args.repeats} run(s) per instance")
    print(f"{'n':>5} {'kind':<10} {'solver':<11} {'scipy s':>9} {'x scipy median':>15} {'[min, max]':>16}  note")
    for n in args.sizes:
        for kind in args.kinds:
            ratios, scipy_seconds, suboptimal = cell(n, kind, rng, args.instances, args.repeats)
            for name in [k for k in SOLVERS if k in ratios or k in suboptimal]:
                values = ratios.get(name, [])
                note = f"SUBOPTIMAL on {suboptimal[name]} instance(s), not timed there" if name in suboptimal else ""
                shown = (f"{statistics.median(values):15.2f} [{min(values):6.2f}, {max(values):6.2f}]"
                         if values else f"{'-':>15} {'-':>16}")
                print(f"{n:>5} {kind:<10} {name:<11} {statistics.median(scipy_seconds):9.4f} {shown}  {note}",
                      flush=True)
    first, cached = compile_times()
    print(f"\nfirst call in a fresh process: {first:.2f} s with an empty numba cache, "
          f"{cached:.2f} s with the cache filled (import included)")


if __name__ == "__main__":
    main()
