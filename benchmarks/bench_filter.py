"""The barrier safety filter alone, one control step, in show geometry: drones on a 3-D grid
(spacing 1.6·D_s, jittered), hovering with small random velocities and nominal commands, the
default 45° cone and a 50 ms hold. Prints ms per step (median of repeats) and the pairs built.

    python benchmarks/bench_filter.py [--drones 1000 16000 25000] [--repeats 7] [--central 100 1000]

Then, side by side in this process, the same constraints as one centralised QP over all drones
(``min Σ|a_i − â_i|²`` subject to every pair's ``u >= u_min`` on the *sum* of both drones' parts, the
walls and each drone's polytope) solved by OSQP, on a converging cluster whose barriers are active:
time ratio, and whether our answer meets every constraint of the centralised problem.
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
    parser.add_argument("--central", type=int, nargs="*", default=[100, 1000])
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
    if args.central:
        compare_central(args.central, barrier, rng)


def converging_state(n: int, barrier, rng: np.random.Generator):
    """Drones 6.5 m apart on a grid, flying towards its centre, velocities scaled to 0.8 of the largest
    that keeps every pair barrier >= 0 (at the edge itself several pairs conflict: no QP has a solution)."""
    position, _, nominal = show_state(n, 4.0, rng)
    position = position * 6.5 / 6.4
    inward = (position.mean(axis=0) - position) * 0.4 + rng.normal(0, 1.0, (n, 3))
    low, high = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (low + high)
        _, pairs = barrier.constraints(position, mid * inward, np.ones(n, bool))
        low, high = (mid, high) if pairs.given.size == 0 else (low, mid)
    return position, 0.8 * low * inward, 3.0 * nominal


def central_qp(barrier, position, velocity, nominal):
    """The centralised problem as OSQP data: ``min |a − â|²`` over a (3N,) with pair sums, walls, polytopes."""
    from scipy import sparse

    n = position.shape[0]
    walls, pairs = barrier.constraints(position, velocity, np.ones(n, bool))
    rows, cols, values, upper = [], [], [], []
    line = 0
    for k in range(pairs.i.size):  # −nᵀa_i + nᵀa_j >= u_min  <=>  nᵀa_i − nᵀa_j <= −u_min
        for drone, sign in ((pairs.i[k], 1.0), (pairs.j[k], -1.0)):
            rows += [line] * 3
            cols += [3 * drone, 3 * drone + 1, 3 * drone + 2]
            values += list(sign * pairs.axis[k])
        upper.append(-pairs.least[k])
        line += 1
    for drone, row, bound in zip(walls[0], walls[1], walls[2]):
        rows += [line] * 3
        cols += [3 * drone, 3 * drone + 1, 3 * drone + 2]
        values += list(row)
        upper.append(bound)
        line += 1
    polytope = sparse.kron(sparse.eye(n), sparse.csr_matrix(barrier.authority.rows))
    matrix = sparse.vstack([sparse.csr_matrix((values, (rows, cols)), shape=(line, 3 * n)), polytope]).tocsc()
    upper = np.concatenate([upper, np.tile(barrier.authority.bounds, n)])
    return sparse.eye(3 * n, format="csc") * 2.0, -2.0 * nominal.reshape(-1), matrix, upper, pairs


def compare_central(sizes, barrier, rng):
    import osqp

    print("\ncentralised QP (OSQP) | drones | pair constraints | ours ms | OSQP ms | OSQP / ours | ours meets all | objective ours / OSQP")
    for n in sizes:
        position, velocity, nominal = converging_state(n, barrier, rng)
        begin = time.perf_counter()
        ours = barrier.apply(position, velocity, nominal, np.ones(n, bool))
        ours_s = time.perf_counter() - begin
        P, q, A, upper, pairs = central_qp(barrier, position, velocity, nominal)
        begin = time.perf_counter()
        solver = osqp.OSQP()
        solver.setup(P, q, A, np.full(upper.size, -np.inf), upper, verbose=False, eps_abs=1e-7, eps_rel=1e-7,
                     max_iter=200000, polish=True)
        result = solver.solve()
        osqp_s = time.perf_counter() - begin
        meets = bool((A @ ours.accel.reshape(-1) <= upper + 1e-7).all())
        cost = lambda a: float(((a.reshape(-1) - nominal.reshape(-1)) ** 2).sum())  # noqa: E731
        solved = result.info.status in ("solved", "solved inaccurate")
        ratio = cost(ours.accel) / max(cost(result.x), 1e-12) if solved else float("nan")
        print(f"| {n:,} | {pairs.i.size:,} | {1e3 * ours_s:.2f} | {1e3 * osqp_s:.1f} | {osqp_s / ours_s:.0f}x | "
              f"{meets} (infeasible drones: {ours.infeasible.size}) | {ratio:.3f} (OSQP: {result.info.status})")


if __name__ == "__main__":
    main()
