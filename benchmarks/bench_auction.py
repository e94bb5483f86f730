"""The ε-scaling auction start of the sparse Kuhn–Munkres, on and off, side by side in one process.

Run:  python benchmarks/bench_auction.py [--sizes 16000 25000] [--repeats 1]

Instances (N drones, N slots, cold ``assign``):

* ``show``: a take-off grid (2.5 m spacing, ``sqrt(N)`` columns) to a sphere shell of radius
  ``1.2 · sqrt(N)`` m centred 200 m up;
* ``exp1``: the paper's Experiment 1 geometry, a Gaussian cloud (sigma ``200 · sqrt(N / 120)`` m,
  seed 0) to ``v_formation(N)``;

each for ``sum`` and ``sum_squared``. "off" is the same code with
``km.AUCTION_MIN_ROWS`` patched above any size (the KM's column reduction and shortest paths
alone). For each: the wall time of ``assign`` (the best of ``--repeats``), on/off, whether the
two total costs are equal (relative difference), ``verify_points`` of both results, and the rows
the KM re-augmented (``n_reaugmented``: summed over the certificate's rounds; with the auction on,
the rows its finish freed). Then ``sparse_solve`` alone, cold, on the last (final) candidate graph
of the full-size solve, on and off.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarmshape.assignment import assign, verify_points
from swarmshape.assignment.sparse import km, scale
from swarmshape.model.formations import grid_formation, sphere_formation, v_formation

OFF = 1 << 62


def instance(kind, n):
    """Drone positions and slots (m) of ``show`` or ``exp1`` at ``n`` drones."""
    if kind == "show":
        positions = grid_formation(n, columns=int(np.sqrt(n)), spacing_m=2.5).offsets
        return positions, sphere_formation(n, radius_m=1.2 * np.sqrt(n)).offsets + [0.0, 0.0, 200.0]
    rng = np.random.default_rng(0)
    return rng.normal(0.0, 200.0 * np.sqrt(n / 120), (n, 3)), v_formation(n).offsets


class LastGraph:
    """Wraps ``scale.sparse_solve`` to keep the edges of its last call at ``size`` rows."""

    def __init__(self, size):
        self.size, self.edges, self.inner = size, None, km.sparse_solve

    def __call__(self, n, rows, cols, costs, warm=None, rtol=1e-12):
        if n == self.size:
            self.edges = (np.array(rows), np.array(cols), np.array(costs))
        return self.inner(n, rows, cols, costs, warm=warm, rtol=rtol)


def timed(function, repeats):
    best, value = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value


def with_threshold(threshold, function):
    saved = km.AUCTION_MIN_ROWS
    km.AUCTION_MIN_ROWS = threshold
    try:
        return function()
    finally:
        km.AUCTION_MIN_ROWS = saved


def graph_cost(n, edges, col_of_row):
    rows, cols, costs = edges
    keys = rows * n + cols
    order = np.argsort(keys, kind="stable")
    return float(costs[order[np.searchsorted(keys[order], np.arange(n) * n + col_of_row)]].sum())


def run_case(kind, objective, n, repeats, threshold):
    positions, slots = instance(kind, n)
    recorder = LastGraph(n)
    scale.sparse_solve = recorder
    try:
        t_on, on = timed(lambda: with_threshold(threshold, lambda: assign(positions, slots, objective=objective)),
                         repeats)
        edges = recorder.edges
        t_off, off = timed(lambda: with_threshold(OFF, lambda: assign(positions, slots, objective=objective)),
                           repeats)
    finally:
        scale.sparse_solve = recorder.inner
    relative = abs(on.cost - off.cost) / max(abs(off.cost), 1e-300)
    print(f"{kind:5s} {objective:11s} {n:6d} | assign on {t_on:7.2f} s  off {t_off:7.2f} s  ratio {t_on / t_off:5.2f}"
          f" | cost rel diff {relative:.1e} | verify on {verify_points(positions, slots, on)}"
          f" off {verify_points(positions, slots, off)} | re-augmented on {on.n_reaugmented} off {off.n_reaugmented}",
          flush=True)
    rows, cols, costs = edges
    g_on, solved_on = timed(lambda: with_threshold(threshold, lambda: km.sparse_solve(n, rows, cols, costs)), repeats)
    g_off, solved_off = timed(lambda: with_threshold(OFF, lambda: km.sparse_solve(n, rows, cols, costs)), repeats)
    c_on, c_off = graph_cost(n, edges, solved_on[0]), graph_cost(n, edges, solved_off[0])
    print(f"{'':24s} | final graph ({rows.size} edges) sparse_solve cold: on {g_on:6.3f} s  off {g_off:6.3f} s"
          f"  ratio {g_on / g_off:5.2f} | graph cost rel diff {abs(c_on - c_off) / max(abs(c_off), 1e-300):.1e}"
          f" | re-augmented on {solved_on[3]} off {solved_off[3]}", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16000, 25000])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--kinds", nargs="+", default=["show", "exp1"])
    parser.add_argument("--objectives", nargs="+", default=["sum", "sum_squared"])
    args = parser.parse_args()
    threshold = km.AUCTION_MIN_ROWS
    print(f"AUCTION_MIN_ROWS {threshold}, AUCTION_FREED_SHARE {km.AUCTION_FREED_SHARE}", flush=True)
    warm_p, warm_s = instance("show", 1200)
    for objective in args.objectives:  # numba's cached code loaded, both ways
        for setting in (threshold, OFF):
            with_threshold(setting, lambda objective=objective: assign(warm_p, warm_s, objective=objective))
    for n in args.sizes:
        for kind in args.kinds:
            for objective in args.objectives:
                run_case(kind, objective, n, args.repeats, threshold)


if __name__ == "__main__":
    main()
