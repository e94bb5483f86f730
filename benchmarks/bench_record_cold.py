"""Cold solves at record scale (issue 21, item 3): 25,000 drones from a take-off grid to a sphere shell, a torus and a logo.

Run:  python benchmarks/bench_record_cold.py [--drones 25000] [--objectives sum sum_squared]
                                             [--shapes shell torus logo] [--bottleneck-drones 16000]

Each cell runs in a fresh process (after a 300-drone warm-up solve, so numba's cached machine code
is loaded) and reports the wall time of one cold ``assign`` from a take-off grid (2.5 m spacing,
``sqrt(N)`` columns, on the ground) to the shape, whether ``verify_points`` certifies it over all
pairs (not timed), and that process's peak resident memory. Shapes, centred 200 m up:

* ``shell``: a sphere shell of radius ``1.2·sqrt(N)`` m;
* ``torus``: radius ``1.2·sqrt(N)`` m, tube ``0.3·sqrt(N)`` m;
* ``logo``: an SVG logo (a ring around a five-pointed star, drawn here) sampled by
  ``svg_points`` at N / 10 points, 1.5 km wide (neighbours ~3.8 m apart), standing upright, its
  lowest point 200 m up, in ten copies 4 m apart in depth.

Then the bottleneck objective, grid -> shell, at ``--bottleneck-drones`` (the issue's 16,000-drone
target), the same way. Targets: ≤ 10 s and ≤ 3 GB a cell for ``sum`` and ``sum_squared`` at
25,000; ≤ 20 s for the bottleneck at 16,000.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

LOGO = """<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 200 200">
<circle cx="100" cy="100" r="95" fill="none" stroke="#1f77b4"/>
<path d="M100 20 L118 78 L180 78 L130 114 L148 172 L100 136 L52 172 L70 114 L20 78 L82 78 Z"
      fill="none" stroke="#ff7f0e"/>
</svg>"""
LOGO_LAYERS = 10


def shape_points(shape, n):
    """The ``n`` slots (m) of ``shape`` (module docstring)."""
    from swarmshape.model.formations import sphere_formation, torus_formation
    from swarmshape.shows import svg_points

    scale = np.sqrt(n)
    if shape == "shell":
        return sphere_formation(n, radius_m=1.2 * scale).offsets + [0.0, 0.0, 200.0]
    if shape == "torus":
        return torus_formation(n, radius_m=1.2 * scale, tube_radius_m=0.3 * scale).offsets + [0.0, 0.0, 200.0]
    per_layer = -(-n // LOGO_LAYERS)
    flat = svg_points(LOGO, per_layer, size=1500.0).points  # x, y in the drawing's plane
    upright = np.column_stack([flat[:, 0], np.zeros(per_layer), flat[:, 1]])
    layers = [upright + [0.0, 4.0 * k, 0.0] for k in range(LOGO_LAYERS)]
    cloud = np.concatenate(layers)[:n]
    return cloud - cloud.mean(axis=0) + [0.0, 0.0, 200.0 + 750.0]


def cell(objective, shape, n):
    """One measurement in this process: a JSON line."""
    from swarmshape.assignment import assign, verify_points
    from swarmshape.model.formations import grid_formation

    ground = grid_formation(n, columns=int(np.sqrt(n)), spacing_m=2.5).offsets
    sky = shape_points(shape, n)
    assign(ground[:300], sky[:300], objective=objective)
    begin = time.perf_counter()
    result = assign(ground, sky, objective=objective)
    seconds = time.perf_counter() - begin
    certified = bool(verify_points(ground, sky, result))
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"objective": objective, "shape": shape, "n": n, "seconds": seconds, "certified": certified,
                      "peak_mb": peak_mb}))


def run_cell(objective, shape, n):
    output = subprocess.run([sys.executable, __file__, "--cell", objective, shape, str(n)], capture_output=True,
                            text=True, check=False)
    lines = [line for line in output.stdout.splitlines() if line.startswith("{")]
    if output.returncode != 0 or not lines:
        return {"objective": objective, "shape": shape, "n": n, "error": output.stderr.strip().splitlines()[-1:]}
    return json.loads(lines[-1])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=25000)
    parser.add_argument("--objectives", nargs="*", default=["sum", "sum_squared"], help="none: the bottleneck cell only")
    parser.add_argument("--shapes", nargs="+", default=["shell", "torus", "logo"])
    parser.add_argument("--bottleneck-drones", type=int, default=16000, help="0: no bottleneck cell")
    parser.add_argument("--cell", nargs=3, metavar=("OBJECTIVE", "SHAPE", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.cell:
        return cell(args.cell[0], args.cell[1], int(args.cell[2]))
    cells = [(o, s, args.drones) for o in args.objectives for s in args.shapes]
    if args.bottleneck_drones:
        cells.append(("bottleneck", "shell", args.bottleneck_drones))
    print("| objective | N | grid → | cold assign | certified | peak MB |")
    print("|---|---|---|---|---|---|", flush=True)
    for objective, shape, n in cells:
        row = run_cell(objective, shape, n)
        if "error" in row:
            print(f"| {objective} | {n:,} | {shape} | error: {row['error']} | | |", flush=True)
            continue
        print(f"| {objective} | {n:,} | {shape} | {row['seconds']:.2f} s | {row['certified']} | "
              f"{row['peak_mb']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
