"""Collision-safe transitions: close pairs in the default mode vs the safe (CAPT) mode.

Run:  python benchmarks/bench_safety.py [--cases 1000] [--spare-cases 200] [--seed 0] [--jobs 2]

Each case: N followers (20..200) in a random start formation, switched at t = 1 s to a random
target formation; both formations trail the leader (lines, grid) or surround it (circle, sphere)
at random spacings scaled so that every two slots are at least 2√2·R apart (R = safety
distance / 2 = 2.5 m). The leader flies straight and level at 50 m/s. Two runs per case, same
seed: the default mode (total-distance assignment, braking law straight to the slot) and the safe
mode (squared-distance assignment, CAPT legs in the leader's frame under one shared time profile
per leg, with a lift or expand-and-lift detour where a straight path would pass the leader; only
where no plan meets the proof's conditions is the reactive separation layer switched on). Counted: cases with a pair closer than the safety
distance, distinct close pairs, and the cost of safety: makespan (time until every follower is
within tolerance) and total path length, safe / default.

Spare drones (``--spare-cases``): N followers (20..120) on a random formation of N slots, switched
at t = 1 s to one of M < N slots (1..N/4 spares), both given as CSV files of the templates' slots
(so the spares park above the formation); safe mode only, with the scenario's default objective
(total distance) or squared distance, slots kept ``on_change`` or ``every_step``. The bar: zero
close pairs in every case (before the fix, the keeping after each transition swapped parked
spares lined up along the heading, which tie in total distance against the look-ahead slots).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy.spatial.distance import pdist

from swarmshape.model.formations import circle_formation, grid_formation, lines_formation, sphere_formation
from swarmshape.model import FormationConfig, make_formation, scenario_from_dict
from swarmshape.sim.loop import simulate

SAFETY_M = 5.0
NEED_M = 2 * math.sqrt(2) * SAFETY_M / 2
SHAPES = {
    "lines": lambda n, rng: {"shape": "lines", "lines": int(rng.integers(1, 5)), "line_spacing_m": 1.0, "spacing_m": 1.0},
    "grid": lambda n, rng: {"shape": "grid", "columns": int(rng.integers(3, 12)), "spacing_m": 1.0},
    "circle": lambda n, rng: {"shape": "circle", "layers": int(rng.integers(1, 4)), "layer_spacing_m": 1.0,
                              "radius_m": 1.0, "radius_step_m": 1.0},
    "sphere": lambda n, rng: {"shape": "sphere", "radius_m": 1.0},
}
BUILD = {"lines": lambda n, c: lines_formation(n, lines=c["lines"], line_spacing_m=1.0, spacing_m=1.0),
         "grid": lambda n, c: grid_formation(n, columns=c["columns"], spacing_m=1.0),
         "circle": lambda n, c: circle_formation(n, layers=c["layers"], layer_spacing_m=1.0, radius_m=1.0, radius_step_m=1.0),
         "sphere": lambda n, c: sphere_formation(n, radius_m=1.0)}
LENGTH_KEYS = {"lines": ("line_spacing_m", "spacing_m"), "grid": ("spacing_m",),
               "circle": ("layer_spacing_m", "radius_m", "radius_step_m"), "sphere": ("radius_m",)}


def random_formation(n, rng):
    """A template config whose slots (and the leader at 0) are all >= 2√2 R apart, randomly larger."""
    shape = str(rng.choice(list(SHAPES)))
    config = SHAPES[shape](n, rng)
    unit = BUILD[shape](n, config).offsets
    gap = min(pdist(np.vstack([unit, np.zeros((1, 3))])).min(), 1e9)
    scale = NEED_M / gap * rng.uniform(1.0, 3.0)
    for key in LENGTH_KEYS[shape]:
        config[key] = config[key] * scale
    return config


def scenario(n, start, target, transition, seed):
    return scenario_from_dict({
        "name": "bench-safety", "seed": seed, "duration_s": 40.0, "dt_s": 0.02, "control_period_s": 0.1,
        "record_period_s": 0.2, "tolerance_m": 1.0, "safety_distance_m": SAFETY_M, "formation": "start",
        "swarm": {"n_drones": n + 1, "initial": "formation", "initial_spread_m": 0.0},
        "vehicle": {"max_accel_mps2": 20.0, "max_speed_mps": 200.0},
        "dynamics": {"thrust_cone": False},  # the unconstrained point mass: CAPT's perfect-tracking setting
        "leader": {"start_m": [0.0, 0.0, 500.0], "start_speed_mps": 50.0, "target_m": [5000.0, 0.0, 500.0],
                   "target_speed_mps": 50.0, "arrival_s": 100.0},  # 5 km in 100 s: a constant 50 m/s
        "assignment": {"objective": "sum_squared" if transition == "safe" else "sum", "policy": "on_change",
                       "transition": transition},
        "formations": {"start": start, "target": target},
        "events": [{"at_s": 1.0, "formation": "target"}],
    })


def draw_case(rng):
    n = int(rng.integers(20, 201))
    return n, random_formation(n, rng), random_formation(n, rng)


def run_case(case):
    n, start, target, seed = case
    out = {}
    for mode in ("direct", "safe"):
        result = simulate(scenario(n, start, target, mode, seed))
        summary = result.summary()
        phase = summary["phases"][-1]
        switch = [t for t in summary["transitions"] if t["at_s"] == 1.0]
        out[mode] = (summary["close_pairs"], summary["min_separation_m"], phase["assembled_s"],
                     summary["total_path_length_m"], [t["capt_precondition"] for t in summary["transitions"]],
                     switch[0]["route"] if switch else None)
    return n, out


def draw_spare_case(rng):
    n = int(rng.integers(20, 121))
    m = n - int(rng.integers(1, max(2, n // 4 + 1)))
    return (n, m, random_formation(n, rng), random_formation(m, rng), str(rng.choice(["sum", "sum_squared"])),
            str(rng.choice(["on_change", "every_step"])))


def run_spare_case(case):
    """One safe-mode run of N followers switched to M < N slots, both formations as CSV files."""
    n, m, start, target, objective, policy, seed = case
    with tempfile.TemporaryDirectory() as folder:
        formations = {}
        for name, count, config in (("start", n, start), ("target", m, target)):
            offsets = make_formation(FormationConfig(**config), count, name).offsets
            path = f"{folder}/{name}.csv"
            np.savetxt(path, offsets, delimiter=",", header="x,y,z", comments="", fmt="%.6f")
            formations[name] = {"shape": "csv", "path": path}
        s = scenario(n, start, target, "safe", seed).model_dump()
        s["assignment"].update(objective=objective, policy=policy)
        s.update(duration_s=30.0, formations=formations)
        summary = simulate(scenario_from_dict(s)).summary()
    switch = [t for t in summary["transitions"] if t["at_s"] == 1.0]
    outside = [(t["at_s"], t["min_start_gap_m"], t["min_goal_gap_m"], t["min_leader_clearance_m"])
               for t in summary["transitions"] if not t["capt_precondition"]]
    return (n, m, objective, policy, summary["close_pairs"], summary["min_separation_m"], not outside,
            switch[0]["route"] if switch else None, (start["shape"], target["shape"]), outside)


def report_spares(rows):
    pairs = np.array([r[4] for r in rows])
    closest = np.array([r[5] for r in rows])
    print(f"spares: {len(rows)} cases (N = {min(r[0] for r in rows)}-{max(r[0] for r in rows)} followers, "
          f"{min(r[0] - r[1] for r in rows)}-{max(r[0] - r[1] for r in rows)} spares), safe mode: cases with a pair "
          f"< {SAFETY_M:g} m: {np.count_nonzero(pairs)}/{len(rows)}, close pairs in all {pairs.sum()}, closest "
          f"approach {closest.min():.2f} m")
    for objective in ("sum", "sum_squared"):
        for policy in ("on_change", "every_step"):
            chosen = [r for r in rows if r[2] == objective and r[3] == policy]
            if chosen:
                print(f"  {objective:<11} {policy:<10} {len(chosen):>4} cases, close pairs {sum(r[4] for r in chosen)}, "
                      f"closest {min(r[5] for r in chosen):.2f} m")
    routes = Counter(r[7] for r in rows)
    print("  routes of the switch: " + ", ".join(f"{k} {v}" for k, v in sorted(routes.items())) +
          f"; every plan met the proof's conditions in {sum(r[6] for r in rows)}/{len(rows)} cases")
    for r in rows:
        for at, start_gap, goal_gap, clearance in r[9]:
            print(f"  outside the proof: N = {r[0]}, M = {r[1]}, {r[8][0]} -> {r[8][1]}, plan at {at:g} s: gaps "
                  f"{start_gap:.3f} m (start), {goal_gap:.3f} m (goal) of {NEED_M:.3f} m, leader clearance "
                  f"{clearance:.2f} m; close pairs {r[4]}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--spare-cases", type=int, default=200, help="cases with spare drones (N > M, CSV)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (the cases are independent)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    cases = [(*draw_case(rng), args.seed + k) for k in range(args.cases)]  # drawn in order: same cases for any --jobs
    spare_rng = np.random.default_rng([args.seed, 1])
    spare_cases = [(*draw_spare_case(spare_rng), args.seed + k) for k in range(args.spare_cases)]
    rows, start = [], time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as pool:
        for row in pool.map(run_case, cases, chunksize=4):
            rows.append(row)
            if len(rows) % 50 == 0:
                print(f"  {len(rows)} cases, {time.perf_counter() - start:.0f} s", flush=True)
        spare_rows = list(pool.map(run_spare_case, spare_cases, chunksize=4))
    if spare_rows:
        report_spares(spare_rows)
    if not rows:
        return
    for mode in ("direct", "safe"):
        pairs = np.array([r[1][mode][0] for r in rows])
        closest = np.array([r[1][mode][1] for r in rows])
        print(f"{mode:<7} cases with a pair < {SAFETY_M:g} m: {np.count_nonzero(pairs)}/{len(rows)}, "
              f"close pairs in all {pairs.sum()}, closest approach {closest.min():.2f} m")
    routes = Counter(r[1]["safe"][5] for r in rows)
    print("safe mode routes of the switch: " + ", ".join(f"{k} {v}" for k, v in sorted(routes.items())))
    proven = [r for r in rows if all(r[1]["safe"][4])]
    print(f"safe mode: every plan met the proof's conditions in {len(proven)}/{len(rows)} cases; "
          f"close pairs in those: {sum(r[1]['safe'][0] for r in proven)}; in the others: "
          f"{sum(r[1]['safe'][0] for r in rows if r not in proven)}")
    both = [r for r in rows if r[1]["direct"][2] is not None and r[1]["safe"][2] is not None]
    makespan = np.array([r[1]["safe"][2] / max(r[1]["direct"][2], 1e-9) for r in both])
    length = np.array([r[1]["safe"][3] / r[1]["direct"][3] for r in rows])
    print(f"cost of safety (safe / default): makespan median {np.median(makespan):.2f}x "
          f"(p90 {np.percentile(makespan, 90):.2f}x, {len(both)} cases where both settled), "
          f"path length median {np.median(length):.3f}x (p90 {np.percentile(length, 90):.3f}x)")
    for route in sorted(routes):
        chosen = np.array([r[1]["safe"][2] / max(r[1]["direct"][2], 1e-9) for r in both if r[1]["safe"][5] == route])
        if chosen.size:
            print(f"  makespan, {route}: median {np.median(chosen):.2f}x (p90 {np.percentile(chosen, 90):.2f}x, "
                  f"{chosen.size} cases)")
    never = [m for m in ("direct", "safe") if any(r[1][m][2] is None for r in rows)]
    for mode in never:
        print(f"{mode}: {sum(r[1][mode][2] is None for r in rows)} cases did not settle within 39 s")


if __name__ == "__main__":
    main()
