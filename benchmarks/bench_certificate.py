"""The all-pairs certificate ``verify_points``: its time per objective, and what the exact per-pair check costs.

For each objective, one sparse 16,000-drone result (take-off grid 2.5 m apart to a sphere shell of
radius 1.2·√N m at 200 m, and the paper's Experiment 1 geometry scaled: a σ = 200·√(N/120) m cloud
to a 3-layer V) is certified by ``verify_points`` (median of ``--repeats``), and, on the same
duals, the all-pairs pass the certificate used before its tolerance became per pair
(``all_pairs_violations``: the plain ``C - u - v`` against one tolerance), in the same process:
the ratio is the price of computing each reduced cost exactly (two-sum) with its own tolerance.

    python benchmarks/bench_certificate.py [--drones 16000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def instances(n, rng):
    from swarmshape.model.formations import grid_formation, sphere_formation, v_formation

    ground = grid_formation(n, columns=int(np.ceil(np.sqrt(n))), spacing_m=2.5).offsets
    sky = sphere_formation(n, radius_m=1.2 * np.sqrt(n)).offsets + [0.0, 0.0, 200.0]
    cloud = rng.normal(0.0, 200.0 * np.sqrt(n / 120), (n, 3))
    return {"show": (ground, sky), "exp1": (cloud, v_formation(n).offsets)}


def median_seconds(function, repeats):
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        value = function()
        walls.append(time.perf_counter() - start)
    return float(np.median(walls)), value


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=16000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    from swarmshape.assignment import assign, verify_points
    from swarmshape.assignment.sparse import all_pairs_violations

    rng = np.random.default_rng(0)
    warm = rng.random((300, 3)), rng.random((300, 3))
    for objective in ("sum", "sum_squared", "bottleneck"):  # compile (or load) everything first
        verify_points(*warm, assign(*warm, objective=objective))
    print(f"{'case':<6} {'objective':<12} {'verify_points s':>16} {'plain pass s':>13} {'ratio':>6}  certified")
    for case, (positions, slots) in instances(args.drones, rng).items():
        for objective in ("sum", "sum_squared", "bottleneck"):
            result = assign(positions, slots, objective=objective)
            certify, certified = median_seconds(lambda: verify_points(positions, slots, result), args.repeats)
            origin = slots.mean(axis=0)
            plain, _ = median_seconds(lambda: all_pairs_violations(
                positions - origin, slots - origin, result.drone_duals, result.slot_duals,
                objective == "sum_squared", 1e-9, keep=1), args.repeats)
            print(f"{case:<6} {objective:<12} {certify:16.2f} {plain:13.2f} {certify / plain:6.2f}  {certified}",
                  flush=True)


if __name__ == "__main__":
    main()
