"""The plan-* operations and strict input of `swarmshape serve`, called as the plugin's client calls them.

Every request is a gzip-compressed JSON POST (``call`` from test_serve, as ``sbstudio/api/base.py``
sends it) with the fields ``sbstudio/api/studio.py`` builds; every check is a property a wrong
answer would break, computed here independently of the library (brute-force distances,
closed-form or piecewise-linear closest approaches, finite differences of the keyframes).
"""

import itertools
import math

import numpy as np
import pytest

from swarmshape.model.formations import grid_formation, sphere_formation
from swarmshape.serve import API_VERSION, FEATURES, MAX_POINTS

from test_serve import call, server  # noqa: F401  (the fixture, one server for this module)


def brute_min_within_groups(points, groups, horizontal=False):
    xyz = points[:, :2] if horizontal else points
    gap = np.linalg.norm(xyz[:, None] - xyz[None], axis=2)
    same = (groups[:, None] == groups[None]) & ~np.eye(len(points), dtype=bool)
    return gap[same].min() if same.any() else np.inf


def greedy_in_order(points, min_distance):
    """The plugin's own fallback (``decompose_points_locally``): first group without a conflict, in index order."""
    groups = []
    for i, p in enumerate(points):
        g = 0
        while any(groups[j] == g and np.linalg.norm(points[j] - p) < min_distance for j in range(i)):
            g += 1
        groups.append(g)
    return np.array(groups)


def test_version_gates_plan_takeoff_and_limits_list_what_is_served(server):  # noqa: F811
    status, _, version = call(server, "queries/version")
    parsed = tuple(int(p) for p in version["version"].split("."))
    assert status == 200 and version["version"] == API_VERSION
    assert parsed >= (2, 43, 0)  # the plugin calls plan-takeoff from 2.43.0 on ...
    assert parsed >= (2, 31, 3)  # ... and refuses servers below 2.31.3
    status, _, limits = call(server, "queries/limits")
    assert status == 200 and limits["num_drones"] >= 25_000 and limits["num_drones"] == MAX_POINTS
    assert set(limits["features"]) == set(FEATURES) >= {"plan-takeoff", "plan-landing", "plan-smart-rth", "decompose"}
    assert set(limits["export_formats"]) == {"skyc", "csv", "plot"}


def test_plan_takeoff_groups_are_apart_fewest_proven_and_less_downwash(server):  # noqa: F811
    rng = np.random.default_rng(0)
    grid = grid_formation(144, columns=12, spacing_m=2.0).offsets[rng.permutation(144)]
    status, _, answer = call(server, "operations/plan-takeoff",
                             {"version": 1, "min_distance": 3.0, "points": grid.tolist()})
    assert status == 200 and answer["version"] == 1
    groups = np.array(answer["groups"])
    assert groups.shape == (144,) and set(groups.tolist()) == set(range(groups.max() + 1))
    assert brute_min_within_groups(grid, groups, horizontal=True) >= 3.0 - 1e-9
    # a 2 m grid under 3 m is the king's graph: a 2 x 2 block needs 4 groups, and 4 are used
    assert groups.max() + 1 == 4 == answer["lower_bound"] and answer["minimal"]
    # downwash: pairs closer than 3 m, weighted 1/Δ² by the layers between them; no more than the
    # natural 4-colouring of the grid (row and column parity) stacked in its own order, or on
    # average over all 24 orders; and fewer groups than the plugin's own greedy fallback
    close = np.array([(i, j) for i in range(144) for j in range(i + 1, 144)
                      if np.hypot(*(grid[i, :2] - grid[j, :2])) < 3.0])

    def cost(g):
        return float((1.0 / np.abs(g[close[:, 0]] - g[close[:, 1]]) ** 2).sum())

    column, row = (np.round((grid[:, :2] - grid[:, :2].min(axis=0)) / 2.0).astype(int) % 2).T
    parity = 2 * row + column
    orders = [cost(np.array(order)[parity]) for order in itertools.permutations(range(4))]
    assert answer["downwash"] == pytest.approx(cost(groups)) and cost(groups) <= min(cost(parity), np.mean(orders))
    assert greedy_in_order(grid, 3.0).max() + 1 > groups.max() + 1


def test_plan_takeoff_on_an_uneven_field_measures_horizontally(server):  # noqa: F811
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(0, 25, 120), rng.uniform(0, 25, 120), rng.uniform(0, 4, 120)])
    status, _, answer = call(server, "operations/plan-takeoff",
                             {"version": 1, "min_distance": 2.5, "points": points.tolist()})
    groups = np.array(answer["groups"])
    assert status == 200 and brute_min_within_groups(points, groups, horizontal=True) >= 2.5 - 1e-9
    assert groups.max() + 1 <= greedy_in_order(points * [1, 1, 0], 2.5).max() + 1
    assert answer["lower_bound"] <= groups.max() + 1


@pytest.mark.parametrize("method", ["greedy", "balanced"])
def test_decompose_groups_are_apart_in_3d(server, method):  # noqa: F811
    rng = np.random.default_rng(2)
    points = rng.uniform(0, 20, (150, 3))
    status, _, answer = call(server, "operations/decompose",
                             {"version": 1, "method": method, "min_distance": 3.0, "points": points.tolist()})
    groups = np.array(answer["groups"])
    assert status == 200 and answer["version"] == 1
    assert brute_min_within_groups(points, groups) >= 3.0 - 1e-9
    assert groups.max() + 1 <= greedy_in_order(points, 3.0).max() + 1
    if method == "balanced":
        sizes = np.bincount(groups)
        greedy_sizes = np.bincount(np.array(call(server, "operations/decompose", {
            "version": 1, "method": "greedy", "min_distance": 3.0, "points": points.tolist()})[2]["groups"]))
        assert sizes.size == greedy_sizes.size and sizes.max() - sizes.min() <= greedy_sizes.max() - greedy_sizes.min()


def landing_min_distance(points, start, duration, target_altitude, spindown, min_distance):
    """Smallest ratio over pairs of the closest approach while both motors run (vertical motion,
    piecewise-linear z, exact) to what must be kept: min_distance, or the distance at the start if less."""
    n = len(points)
    land = start + duration
    worst = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            h2 = float(np.sum((points[i, :2] - points[j, :2]) ** 2))
            end = min(land[i], land[j]) + spindown
            knots = np.unique(np.clip([0.0, start[i], land[i], start[j], land[j], end], 0.0, end))

            def z(k, t):
                return np.where(t <= start[k], points[k, 2], np.maximum(
                    target_altitude, points[k, 2] - (t - start[k]) * (points[k, 2] - target_altitude)
                    / max(duration[k], 1e-300)))

            dz = z(i, knots) - z(j, knots)
            crossing = np.any(np.sign(dz[:-1]) * np.sign(dz[1:]) < 0)
            closest = 0.0 if crossing else np.abs(dz).min()
            kept = min(min_distance, float(np.linalg.norm(points[i] - points[j])))
            worst = min(worst, math.sqrt(h2 + closest**2) / kept)
    return worst


def test_plan_landing_keeps_running_drones_apart_and_respects_spindown(server):  # noqa: F811
    rng = np.random.default_rng(3)
    columns = grid_formation(36, columns=6, spacing_m=2.0).offsets[:, :2]
    points = np.vstack([np.column_stack([columns, np.full(36, z)]) for z in (12.0, 15.5, 19.0)])
    points += rng.uniform(-0.3, 0.3, (108, 3))  # same-layer neighbours start 1.4-2.6 m apart: kept so
    request = {"version": 1, "points": points.tolist(), "min_distance": 3.0, "velocity": 1.5,
               "target_altitude": 0.0, "spindown_time": 4.0}
    status, _, answer = call(server, "operations/plan-landing", request)
    assert status == 200 and answer["version"] == 1
    start, duration = np.array(answer["start_times"]), np.array(answer["durations"])
    assert (start >= 0).all() and np.allclose(duration, points[:, 2] / 1.5)  # straight down at the velocity
    assert landing_min_distance(points, start, duration, 0.0, 4.0, 3.0) >= 1.0 - 1e-9
    # the schedule is the earliest one: a drone without a lower close neighbour lands at once
    h = np.hypot(*(points[:, None, :2] - points[None, :, :2]).transpose(2, 0, 1))
    alone = ~((h < 3.0) & (points[None, :, 2] < points[:, None, 2])).any(axis=1)
    assert alone.any() and np.allclose(start[alone], 0.0)
    # with no spin-down the same drones land sooner, never later
    faster = call(server, "operations/plan-landing", {**request, "spindown_time": 0.0})[2]
    assert max(np.add(faster["start_times"], faster["durations"])) < (start + duration).max()


def plugin_keyframes(start, duration, inner, p, q):
    """The path points the plugin's return-to-home operator keys, LINEAR between them."""
    rows = ([(0.0, *p)] if start > 0 else []) + [(start, *p)] + [tuple(r) for r in inner] + [(start + duration, *q)]
    return np.array(rows, dtype=float)


def kept(points_from, points_to, i, j, min_distance):
    """What a pair must keep: min_distance, or its distance at the start or the end if less."""
    return min(min_distance, float(np.linalg.norm(points_from[i] - points_from[j])),
               float(np.linalg.norm(points_to[i] - points_to[j])))


def piecewise_min_distance(a, b):
    """Closest approach of two LINEAR keyframe tracks (t, x, y, z), each held before and after."""
    times = np.unique(np.concatenate([a[:, 0], b[:, 0]]))

    def at(track, t):
        return np.stack([np.interp(t, track[:, 0], track[:, c]) for c in (1, 2, 3)], axis=1)

    r = at(a, times) - at(b, times)
    d = np.diff(r, axis=0)
    dd = (d * d).sum(axis=1)
    tau = np.clip(np.where(dd > 0, -(r[:-1] * d).sum(axis=1) / np.where(dd > 0, dd, 1), 0), 0, 1)
    closest = np.linalg.norm(r[:-1] + tau[:, None] * d, axis=1)
    return min(closest.min(initial=np.inf), np.linalg.norm(r, axis=1).min())


def test_plan_smart_rth_is_collision_free_and_within_limits(server):  # noqa: F811
    rng = np.random.default_rng(4)
    n = 64
    home = grid_formation(n, columns=8, spacing_m=3.0).offsets + [0.0, 0.0, 10.0]
    source = sphere_formation(n, radius_m=14.0).offsets[rng.permutation(n)] + [0.0, 0.0, 40.0]
    request = {"version": 1, "source": source.tolist(), "target": home.tolist(), "max_velocity_xy": 4.0,
               "max_velocity_z": 2.0, "max_acceleration": 4.0, "min_distance": 3.0,
               "rth_model": "straight_line_with_neck"}
    status, _, answer = call(server, "operations/plan-smart-rth", request)
    assert status == 200 and answer["version"] == 1, answer
    assert len(answer["start_times"]) == len(answer["durations"]) == len(answer["inner_points"]) == n
    tracks = [plugin_keyframes(s, d, inner, p, q) for s, d, inner, p, q in
              zip(answer["start_times"], answer["durations"], answer["inner_points"], source, home)]
    for track, start, p, q in zip(tracks, answer["start_times"], source, home):
        assert np.all(np.diff(track[:, 0]) > 0) and np.allclose(track[0, 1:], p) and np.allclose(track[-1, 1:], q)
        moving = track[1:] if start > 0 else track  # from the start on (before it the drone holds at p)
        dt = np.diff(moving[:, 0])
        v = np.diff(moving[:, 1:], axis=0) / dt[:, None]
        assert np.hypot(v[:, 0], v[:, 1]).max() <= 4.0 + 1e-9 and np.abs(v[:, 2]).max() <= 2.0 + 1e-9
        # the velocity between the pieces' midpoints, from rest and to rest: its slope is the acceleration
        padded = np.vstack([np.zeros(3), v, np.zeros(3)])
        half = np.concatenate([[0.0], dt, [0.0]]) / 2
        assert (np.linalg.norm(np.diff(padded, axis=0), axis=1) / (half[:-1] + half[1:])).max() <= 4.0 + 1e-6
    assert min(piecewise_min_distance(tracks[i], tracks[j]) / kept(source, home, i, j, 3.0)
               for i in range(n) for j in range(i + 1, n)) >= 1.0 - 1e-9
    assert answer["clearance"] >= 3.0 - 1e-6  # the sphere and the grid are 3 m or more apart
    assert max(np.add(answer["start_times"], answer["durations"])) == pytest.approx(answer["total_duration"])


def test_plan_smart_rth_with_optimal_matching_answers_per_home(server):  # noqa: F811
    rng = np.random.default_rng(5)
    home = grid_formation(30, columns=6, spacing_m=3.5).offsets + [0.0, 0.0, 10.0]
    source = rng.uniform(-12, 12, (24, 3)) * [1, 1, 0.3] + [0, 0, 35.0]
    status, _, answer = call(server, "operations/plan-smart-rth", {
        "version": 1, "source": source.tolist(), "target": home.tolist(), "max_velocity_xy": 5.0,
        "max_velocity_z": 2.5, "max_acceleration": 3.0, "min_distance": 3.0, "matching_method": "optimal"})
    assert status == 200, answer
    mapping = answer["mapping"]
    assert len(mapping) == 30 and sorted(m for m in mapping if m is not None) == list(range(24))
    homes = [j for j in range(30) if mapping[j] is not None]
    tracks = [plugin_keyframes(answer["start_times"][j], answer["durations"][j], answer["inner_points"][j],
                               source[mapping[j]], home[j]) for j in homes]
    start, end = source[[mapping[j] for j in homes]], home[homes]
    assert min(piecewise_min_distance(tracks[a], tracks[b]) / kept(start, end, a, b, 3.0)
               for a in range(len(homes)) for b in range(a + 1, len(homes))) >= 1.0 - 1e-9


POINTS = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 0.0]]
STRICT = [
    ("operations/match-points", {"source": [[0, 0, "1"]], "target": [[0, 0, 0]]}, "source.0.2: Input should be a valid number"),
    ("operations/plan-transition", {"source": [[0, 0, 0]], "target": [[1e200, 0, 0]], "max_velocity_xy": 5,
                                    "max_velocity_z": 2, "max_acceleration": 1}, "target.0.0: Input should be less than"),
    ("operations/plan-takeoff", {"min_distance": "3", "points": POINTS}, "min_distance: Input should be a valid number"),
    ("operations/plan-takeoff", {"min_distance": 3, "points": [[0, 0, True]]}, "points.0.2"),
    ("operations/decompose", {"method": "best", "min_distance": 3, "points": POINTS}, "method: 'best' is not provided"),
    ("operations/plan-landing", {"points": POINTS, "min_distance": 3, "velocity": 0}, "velocity: Input should be greater than 0"),
    ("operations/plan-landing", {"points": [[0, 0, 5], [4, 0, -1]], "min_distance": 3, "velocity": 1},
     "point 1 is 1.000 m below target_altitude"),
    ("operations/plan-smart-rth", {"source": POINTS, "target": POINTS[:2], "max_velocity_xy": 4, "max_velocity_z": 2,
                                   "max_acceleration": 4, "min_distance": 3}, "target: 2 homes for 3 drones"),
    ("operations/plan-smart-rth", {"source": POINTS, "target": POINTS, "max_velocity_xy": 4, "max_velocity_z": 2,
                                   "max_acceleration": 4, "min_distance": 3, "rth_model": "curved"},
     "rth_model: 'curved' is not provided"),
    ("operations/plan-takeoff", {"version": "1", "min_distance": 3, "points": POINTS}, "version"),
]


@pytest.mark.parametrize("path,data,detail", STRICT, ids=[f"{p}-{d[:30]}" for p, _, d in STRICT])
def test_strict_input_is_a_400_with_one_line(server, path, data, detail):  # noqa: F811
    status, kind, answer = call(server, path, {"version": 1, **data})
    assert status == 400 and kind == "application/json", answer
    assert detail in answer["detail"] and "\n" not in answer["detail"]


@pytest.mark.parametrize("path,field", [("operations/match-points", "source"), ("operations/plan-transition", "target"),
                                        ("operations/plan-takeoff", "points"), ("operations/decompose", "points"),
                                        ("operations/plan-landing", "points"), ("operations/plan-smart-rth", "source")])
def test_a_point_given_twice_is_refused_with_both_indices(server, path, field):  # noqa: F811
    points = [[float(i) * 4, 0.0, 10.0] for i in range(6)] + [[8.0, 0.0, 10.0]]
    data = {"version": 1, "source": [[float(i) * 4, 9.0, 30.0] for i in range(7)],
            "target": [[float(i) * 4, 20.0, 12.0] for i in range(7)], "points": [[0, 0, 0]],
            "min_distance": 3.0, "velocity": 1.0, "max_velocity_xy": 4.0, "max_velocity_z": 2.0,
            "max_acceleration": 3.0, field: points}
    status, _, answer = call(server, path, data)
    assert status == 400 and f"{field}: points 2 and 6 are the same point [8.0, 0.0, 10.0]" in answer["detail"]


def test_too_many_points_are_refused_before_any_work(server):  # noqa: F811
    too_many = [[float(i), 0.0, 0.0] for i in range(MAX_POINTS + 1)]
    for path, data in (("operations/plan-takeoff", {"min_distance": 3.0, "points": too_many}),
                       ("operations/plan-transition", {"source": too_many, "target": [[0, 0, 0]],
                                                       "max_velocity_xy": 1, "max_velocity_z": 1,
                                                       "max_acceleration": 1})):
        status, _, answer = call(server, path, {"version": 1, **data})  # the count's message: nothing planned
        assert status == 400 and f"{MAX_POINTS + 1:,} points, at most {MAX_POINTS:,}" in answer["detail"]


def test_what_is_not_served_says_why(server):  # noqa: F811
    status, _, answer = call(server, "operations/render", {"input": {"format": "json", "data": {}},
                                                          "output": {"format": "dac"}})
    assert status == 400 and "'dac' is not served (swarmshape serve renders 'skyc', 'csv' and 'plot')" \
        in answer["detail"]
    status, _, answer = call(server, "operations/no-such-thing", {"version": 1})
    assert status == 400 and "not provided by swarmshape serve" in answer["detail"]
