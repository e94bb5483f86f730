"""The barrier safety filter alone, one control step, in show geometry: drones on a 3-D grid
(spacing 1.6·D_s, jittered), hovering with small random velocities and nominal commands, the
default 45° cone and a 50 ms hold. Prints ms per step (median of repeats) and the pairs built.

    python benchmarks/bench_filter.py [--drones 1000 16000 25000] [--repeats 7]

Not yet here (issue 30): the centralised QP of the same constraints by OSQP, side by side.
"""

import argparse
import math
import time

import numpy as np

from swarmshape.safety import Authority, BarrierFilter


def show_state(n: int, safety_distance_m: float, rng: np.random.Generator):
    side = math.ceil(n ** (1 / 3))
    grid = np.stack(np.meshgrid(*(np.arange(side),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)[:n]
    position = grid * 1.6 * safety_distance_m + rng.uniform(-0.5, 0.5, (n, 3)) + [0, 0, 20.0]
    velocity = rng.normal(0.0, 1.0, (n, 3))
    nominal = rng.normal(0.0, 2.0, (n, 3))
    return position, velocity, nominal


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, nargs="+", default=[1000, 16000, 25000])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    authority = Authority.from_cone(math.radians(45.0), 2.0, 360.0, 7.81)
    barrier = BarrierFilter(5.0, 0.05, authority, floor_m=0.0)
    rng = np.random.default_rng(0)
    barrier.apply(*show_state(50, 5.0, rng), np.ones(50, bool))  # compile
    print("drones | ms per step (median) | pairs built | commands changed | infeasible")
    for n in args.drones:
        position, velocity, nominal = show_state(n, 5.0, rng)
        times = []
        for _ in range(args.repeats):
            begin = time.perf_counter()
            step = barrier.apply(position, velocity, nominal, np.ones(n, bool))
            times.append(time.perf_counter() - begin)
        print(f"{n:,} | {1e3 * np.median(times):.2f} | {step.pairs:,} | {step.changed:,} | {step.infeasible.size}")


if __name__ == "__main__":
    main()
