"""Fingerprint the assignment engine's results, to prove a refactor of it changed no bit.

    PYTHONPATH=<old tree>/src python benchmarks/assignment_fingerprint.py --write /tmp/assignment_baseline.json
    python benchmarks/assignment_fingerprint.py --check benchmarks/assignment_fingerprint.json   # the committed baseline

For a fixed set of seeded problems it runs :func:`swarmshape.assign` (and :func:`~swarmshape.verify`,
:func:`~swarmshape.verify_points`, :func:`~swarmshape.linear_sum_assignment`) and hashes (SHA-256 of the
bytes, with dtype and shape) every field of each result: ``slot_of``, ``cost``, ``drone_duals``,
``slot_duals``, ``solver_slot_duals``, ``total_distance_m``, ``max_distance_m``, ``n_reaugmented``,
``method``, ``objective``, ``transform``, and the certificates' answers. The sparse solvers are also
called directly (``solve_geometric``, ``solve_rectangular``) so that their round statistics are
compared as well.

Cases: the dense path (``sum``, ``sum_squared``, ``bottleneck``, the paper's transform, a forbidden mask,
slot priorities, N < M, N > M, warm starts; 50 to 300 drones) and the sparse path (from
``SPARSE_MIN_DRONES``: square ``sum`` / ``sum_squared`` cold and warm, formation keeping, lost drones and
spare drones, slot priorities with and without ties at the cut, ``bottleneck`` square and rectangular, and
the coarse start from 2,000 drones: 3,000 drones from a grid to a sphere). The inputs are generated here
(numpy only), so the fingerprint does not depend on other packages of the tree. About a minute on 2 cores.

``--check`` prints one line per output that differs and ``N of N outputs bit-identical``; exits 1 on any
difference.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time

import numpy as np

RESULT_FIELDS = ("slot_of", "cost", "drone_duals", "slot_duals", "solver_slot_duals", "total_distance_m",
                 "max_distance_m", "n_reaugmented", "method", "objective", "transform")


def digest(value) -> str:
    """SHA-256 of a value's bytes (arrays with dtype and shape; None, str, numbers, enums by value)."""
    if value is None:
        payload = b"None"
    elif isinstance(value, str):
        payload = b"str:" + value.encode()
    elif hasattr(value, "value") and not isinstance(value, np.ndarray):  # an enum
        payload = b"enum:" + str(value.value).encode()
    else:
        array = np.ascontiguousarray(np.asarray(value))
        payload = str(array.dtype).encode() + str(array.shape).encode() + array.tobytes()
    return hashlib.sha256(payload).hexdigest()


def grid_points(count, columns, spacing_m):
    """A horizontal grid (as ``grid_formation``): ``columns`` wide, rows ``spacing_m`` apart (m)."""
    k = np.arange(count)
    row, column = k // columns, k % columns
    return np.stack([-(row + 1) * spacing_m, (column - (columns - 1) / 2) * spacing_m, np.zeros(count)], axis=1)


def sphere_points(count, radius_m):
    """A Fibonacci-lattice spherical shell (as ``sphere_formation``) of radius ``radius_m`` (m)."""
    k = np.arange(count) + 0.5
    z = 1 - 2 * k / count
    azimuth = np.pi * (1 + 5 ** 0.5) * k
    ring = np.sqrt(1 - z * z)
    return radius_m * np.stack([ring * np.cos(azimuth), ring * np.sin(azimuth), z], axis=1)


def cloud(rng, count, sigma_m=200.0):
    return rng.normal(0.0, sigma_m, (count, 3))


class Recorder:
    """Collects ``{case: {output: hash}}``."""

    def __init__(self):
        self.prints = {}
        self.seconds = {}

    def result(self, case, result, positions=None, slots=None, cost=None):
        import swarmshape

        entry = {name: digest(getattr(result, name)) for name in RESULT_FIELDS}
        if positions is not None and result.drone_duals is not None:
            entry["verify_points"] = digest(bool(swarmshape.verify_points(positions, slots, result)))
        if cost is not None and result.drone_duals is not None:
            entry["verify"] = digest(bool(swarmshape.verify(cost, result)))
        self.prints[case] = entry
        return result

    def arrays(self, case, **values):
        self.prints[case] = {name: digest(value) for name, value in values.items()}


def dense_cases(record: Recorder):
    from swarmshape import assign, cost_matrix, linear_sum_assignment

    rng = np.random.default_rng(20240601)
    for objective in ("sum", "sum_squared", "bottleneck"):
        positions, slots = cloud(rng, 200), sphere_points(200, 150.0)
        cost = cost_matrix(positions, slots, objective)
        previous = record.result(f"dense/square/{objective}", assign(positions, slots, objective=objective),
                                 positions, slots, cost)
        moved_p = positions + rng.normal(0.0, 1.0, positions.shape)
        moved_s = slots + [20.0, 0.0, 0.0]
        record.result(f"dense/square/{objective}/warm",
                      assign(moved_p, moved_s, objective=objective, warm_start=previous), moved_p, moved_s,
                      cost_matrix(moved_p, moved_s, objective))
        for n, m in ((150, 250), (300, 180)):
            positions, slots = cloud(rng, n), sphere_points(m, 150.0)
            cost = cost_matrix(positions, slots, objective)
            previous = record.result(f"dense/{n}x{m}/{objective}", assign(positions, slots, objective=objective),
                                     positions, slots, cost)
            moved_p = positions + rng.normal(0.0, 1.0, positions.shape)
            record.result(f"dense/{n}x{m}/{objective}/warm",
                          assign(moved_p, slots, objective=objective, warm_start=previous), moved_p, slots,
                          cost_matrix(moved_p, slots, objective))
    positions, slots = cloud(rng, 100), sphere_points(100, 150.0)
    record.result("dense/paper", assign(positions, slots, transform="paper"), positions, slots,
                  cost_matrix(positions, slots))
    positions, slots = cloud(rng, 120), sphere_points(120, 150.0)
    forbidden = rng.random((120, 120)) < 0.3
    np.fill_diagonal(forbidden, False)
    cost = np.where(forbidden, np.inf, cost_matrix(positions, slots))
    record.result("dense/forbidden", assign(positions, slots, forbidden=forbidden), positions, slots, cost)
    for objective in ("sum", "sum_squared", "bottleneck"):
        positions, slots = cloud(rng, 80), sphere_points(120, 150.0)
        priority = rng.integers(0, 4, 120).astype(float)
        record.result(f"dense/priority/{objective}",
                      assign(positions, slots, objective=objective, slot_priority=priority))
    matrix = rng.random((60, 90))
    rows, cols = linear_sum_assignment(matrix)
    record.arrays("dense/linear_sum_assignment", rows=rows, cols=cols)
    rows, cols = linear_sum_assignment(matrix.T, maximize=True)
    record.arrays("dense/linear_sum_assignment/maximize", rows=rows, cols=cols)


def keeping_steps(record, case, positions, slots, objective, rng, steps=3):
    """Drones near their slots, the formation moves 0.5 m a step: warm solves."""
    from swarmshape import assign

    previous = record.result(f"{case}/start", assign(positions, slots, objective=objective), positions, slots)
    for step in range(steps):
        slots = slots + [0.5, 0.0, 0.0]
        positions = positions + [0.5, 0.0, 0.0] + rng.normal(0.0, 0.05, positions.shape)
        previous = record.result(f"{case}/step{step}",
                                 assign(positions, slots, objective=objective, warm_start=previous), positions, slots)


def sparse_cases(record: Recorder):
    from swarmshape import assign, cost_matrix
    from swarmshape.assignment import SPARSE_MIN_DRONES

    rng = np.random.default_rng(7)
    n = SPARSE_MIN_DRONES + 200
    for objective in ("sum", "sum_squared"):
        positions, slots = cloud(rng, n), sphere_points(n, 300.0) + [0.0, 0.0, 400.0]
        previous = record.result(f"sparse/square/{objective}", assign(positions, slots, objective=objective),
                                 positions, slots, cost_matrix(positions, slots, objective))
        moved_p = positions + rng.normal(0.0, 0.5, positions.shape)
        moved_s = slots + [2.0, 0.0, 0.0]
        record.result(f"sparse/square/{objective}/warm",
                      assign(moved_p, moved_s, objective=objective, warm_start=previous), moved_p, moved_s)
    for objective in ("sum", "sum_squared"):
        slots = sphere_points(n, 1.2 * np.sqrt(n)) + [0.0, 0.0, 200.0]
        positions = slots[rng.permutation(n)] + rng.normal(0.0, 0.4, (n, 3))
        keeping_steps(record, f"sparse/keeping/{objective}", positions, slots, objective, rng)
        kept = np.sort(rng.permutation(n)[: n - 40])
        keeping_steps(record, f"sparse/keeping-lost/{objective}", positions[kept], slots, objective, rng)
    for objective in ("sum", "sum_squared", "bottleneck"):
        for label, n_drones, n_slots in (("lost", n - 50, n), ("spares", n + 60, n)):
            positions, slots = cloud(rng, n_drones), sphere_points(n_slots, 300.0) + [0.0, 0.0, 400.0]
            previous = record.result(f"sparse/{label}/{objective}", assign(positions, slots, objective=objective),
                                     positions, slots, cost_matrix(positions, slots, objective))
            if objective != "bottleneck":
                moved_p = positions + rng.normal(0.0, 0.5, positions.shape)
                record.result(f"sparse/{label}/{objective}/warm",
                              assign(moved_p, slots, objective=objective, warm_start=previous), moved_p, slots)
    positions, slots = cloud(rng, n), sphere_points(n, 300.0) + [0.0, 0.0, 400.0]
    record.result("sparse/square/bottleneck", assign(positions, slots, objective="bottleneck"), positions, slots)
    for objective in ("sum", "sum_squared"):
        positions, slots = cloud(rng, n - 100), sphere_points(n + 100, 300.0)
        tied = rng.integers(0, 3, n + 100).astype(float)  # ties at the cut: rectangular with optional slots
        previous = record.result(f"sparse/priority-tied/{objective}",
                                 assign(positions, slots, objective=objective, slot_priority=tied))
        moved_p = positions + rng.normal(0.0, 0.5, positions.shape)
        record.result(f"sparse/priority-tied/{objective}/warm",
                      assign(moved_p, slots, objective=objective, slot_priority=tied, warm_start=previous))
        distinct = rng.permutation(n + 100).astype(float)  # no ties: square on the n most important slots
        previous = record.result(f"sparse/priority-distinct/{objective}",
                                 assign(positions, slots, objective=objective, slot_priority=distinct))
        record.result(f"sparse/priority-distinct/{objective}/warm",
                      assign(moved_p, slots, objective=objective, slot_priority=distinct, warm_start=previous))


def coarse_cases(record: Recorder):
    """From ``MULTISCALE_MIN`` (2,000) drones the solvers start from a coarse solve."""
    from swarmshape import assign

    rng = np.random.default_rng(11)
    n = 3000
    positions = grid_points(n, int(np.sqrt(n)), 2.5)
    slots = sphere_points(n, 1.2 * np.sqrt(n)) + [0.0, 0.0, 200.0]
    for objective in ("sum_squared", "sum"):
        previous = record.result(f"coarse/show/{objective}", assign(positions, slots, objective=objective),
                                 positions, slots)
        moved_p = positions + rng.normal(0.0, 0.3, positions.shape)
        record.result(f"coarse/show/{objective}/warm",
                      assign(moved_p, slots + [0.5, 0.0, 0.0], objective=objective, warm_start=previous),
                      moved_p, slots + [0.5, 0.0, 0.0])
    kept = np.sort(rng.permutation(n)[: n - 60])
    for objective in ("sum_squared", "sum"):
        record.result(f"coarse/show-lost/{objective}", assign(positions[kept], slots, objective=objective),
                      positions[kept], slots)
    spares = np.vstack([positions, cloud(rng, 40, 20.0)])
    record.result("coarse/show-spares/sum_squared", assign(spares, slots, objective="sum_squared"), spares, slots)


def direct_cases(record: Recorder):
    """The sparse solvers themselves, with their round statistics."""
    from swarmshape.assignment.costs import Objective
    try:
        from swarmshape.assignment.sparse.rectangular import solve_rectangular
        from swarmshape.assignment.sparse.scale import solve_geometric
    except ImportError:  # a tree from before the sub-package layout (for --write on the old code)
        from swarmshape.assignment.rectangular import solve_rectangular
        from swarmshape.assignment.scale import solve_geometric

    rng = np.random.default_rng(3)
    for objective in (Objective.SUM, Objective.SUM_SQUARED):
        positions, slots = cloud(rng, 900), sphere_points(900, 250.0)
        col_of_row, u, v, solver_v, stats = solve_geometric(positions, slots, objective)
        record.arrays(f"direct/geometric/{objective.value}", col_of_row=col_of_row, u=u, v=v, solver_v=solver_v,
                      stats=json.dumps(stats, sort_keys=True))
        col_of_row, u, v, solver_v, stats = solve_geometric(positions, slots, objective, k=2)
        record.arrays(f"direct/geometric/{objective.value}/k2", col_of_row=col_of_row, u=u, v=v,
                      solver_v=solver_v, stats=json.dumps(stats, sort_keys=True))
        rows, columns = cloud(rng, 700), sphere_points(900, 250.0)
        col_of_row, u, v, state, stats = solve_rectangular(rows, columns, objective)
        record.arrays(f"direct/rectangular/{objective.value}", col_of_row=col_of_row, u=u, v=v,
                      state_match=state[0], state_labels=state[1], stats=json.dumps(stats, sort_keys=True))
        optional = rng.random(900) < 0.6
        col_of_row, u, v, state, stats = solve_rectangular(rows, columns, objective, k=2, optional=optional)
        record.arrays(f"direct/rectangular/{objective.value}/optional", col_of_row=col_of_row, u=u, v=v,
                      state_match=state[0], state_labels=state[1], stats=json.dumps(stats, sort_keys=True))


def run_all() -> tuple[dict, dict]:
    record = Recorder()
    for group in (dense_cases, sparse_cases, coarse_cases, direct_cases):
        start = time.perf_counter()
        group(record)
        record.seconds[group.__name__] = round(time.perf_counter() - start, 2)
    return record.prints, record.seconds


def compare(expected: dict, found: dict) -> list[str]:
    """One line per output that differs, is missing or is new."""
    lines = []
    for case in sorted(set(expected) | set(found)):
        old, new = expected.get(case), found.get(case)
        if old is None or new is None:
            lines.append(f"{case}: {'missing' if new is None else 'new'} case")
            continue
        for output in sorted(set(old) | set(new)):
            if old.get(output) != new.get(output):
                lines.append(f"{case}: {output} differs")
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--write", metavar="FILE", help="write the fingerprint to FILE")
    action.add_argument("--check", metavar="FILE", help="compare with the fingerprint in FILE")
    args = parser.parse_args(argv)
    import swarmshape

    print(f"swarmshape from {swarmshape.__file__}")
    prints, seconds = run_all()
    print("seconds:", json.dumps(seconds))
    if args.write:
        with open(args.write, "w") as handle:
            json.dump(prints, handle, indent=1, sort_keys=True)
        print(f"wrote {sum(len(v) for v in prints.values())} outputs of {len(prints)} cases to {args.write}")
        return 0
    with open(args.check) as handle:
        expected = json.load(handle)
    lines = compare(expected, prints)
    for line in lines:
        print(line)
    total = sum(len(v) for v in expected.values())
    same = sum(1 for case, outputs in expected.items() for name, value in outputs.items()
               if prints.get(case, {}).get(name) == value)
    print(f"{same} of {total} outputs bit-identical ({len(expected)} cases)")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
