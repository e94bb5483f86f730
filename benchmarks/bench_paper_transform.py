"""How much the paper's reciprocal transform ``1/(w + eps)`` loses against the exact minimum.

Run:  python benchmarks/bench_paper_transform.py [--seeds 20]

Two settings, 20 seeds each, 119 followers to the slots of a 3-layer V (60 deg, 50 m layers,
100 m spacing):
  * ``assembly``: the paper's Experiment 1 start, a Gaussian cloud with sigma = 200 m per axis;
  * ``near slots``: a swarm already near its slots (sigma = 3 m), after the slots move 20 m.
For each, the excess of ``transform="paper"`` over the exact solution in total distance and in
the longest single path (m, and % of the exact value): mean and worst over the seeds.
"""

from __future__ import annotations

import argparse

import numpy as np

from swarmshape.assignment import assign
from swarmshape.model.formations import v_formation

N_FOLLOWERS = 119


def instances(setting, seed):
    rng = np.random.default_rng(seed)
    slots = v_formation(N_FOLLOWERS).offsets
    if setting == "assembly":
        return rng.normal(0.0, 200.0, (N_FOLLOWERS, 3)), slots
    near = slots[rng.permutation(N_FOLLOWERS)] + rng.normal(0.0, 3.0, (N_FOLLOWERS, 3))
    return near, slots + np.array([20.0, 0.0, 0.0])


def measure(setting, seeds):
    rows = []
    for seed in range(seeds):
        positions, slots = instances(setting, seed)
        exact = assign(positions, slots)
        paper = assign(positions, slots, transform="paper")
        rows.append((paper.total_distance_m - exact.total_distance_m,
                     100 * (paper.total_distance_m / exact.total_distance_m - 1),
                     paper.max_distance_m - exact.max_distance_m,
                     100 * (paper.max_distance_m / exact.max_distance_m - 1),
                     exact.total_distance_m))
    return np.array(rows)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    args = parser.parse_args(argv)
    print(f"{'setting':<11} {'exact total m':>13} {'paper excess total':>24} {'paper excess longest path':>28}")
    print(f"{'':<11} {'mean':>13} {'mean m (%)':>12} {'worst m':>11} {'mean m (%)':>16} {'worst m':>11}")
    for setting in ("assembly", "near slots"):
        r = measure(setting, args.seeds)
        print(f"{setting:<11} {r[:, 4].mean():13.1f} {r[:, 0].mean():7.1f} ({r[:, 1].mean():4.1f}) "
              f"{r[:, 0].max():11.1f} {r[:, 2].mean():9.1f} ({r[:, 3].mean():4.1f}) {r[:, 2].max():11.1f}")
    print(f"\n{args.seeds} seeds each; excess = paper transform minus exact minimum (never negative "
          "for the total: the exact solution is optimal).")


if __name__ == "__main__":
    main()
