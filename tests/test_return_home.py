"""Smart return to home (:func:`swarmshape.shows.plan_smart_rth`): collision-free in continuous time,
within the limits, every close pair of path pieces found, and the same plan as before.

Every check is computed here, independently of the library: the drones' motion is rebuilt from the
answer as the plugin keys it (LINEAR keyframes, held before the start and after the arrival), the
closest approach of every pair of drones — not only the pairs the planner looked at — is solved per
interval between keyframes (numpy), and close pieces are found by brute force over all pairs of
pieces with their own segment distance.
"""

import math

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import swarmshape.shows.return_home as return_home
from swarmshape.model.formations import grid_formation, sphere_formation
from swarmshape.shows import plan_smart_rth, timeline_clearance
from swarmshape.shows.return_home_pairs import close_path_pairs, knot_of
from swarmshape.shows.return_home_paths import drone_paths

LIMITS = dict(max_velocity_xy_mps=8.0, max_velocity_z_mps=3.0, max_acceleration_mps2=4.0)
KEPT = return_home.TOLERANCE_M + 1e-12  # short of the distance by at most the planner's rounding tolerance


# ----------------------------------------------------------------------------------------- independent checks


def tracks(plan, source, target):
    """Per drone with a home: (drone, home, keyframes ``(t, x, y, z)``) as the plugin keys the answer."""
    wire = plan.to_wire()
    mapping = wire.get("mapping") or list(range(len(target)))
    out = []
    for home, drone in enumerate(mapping):
        if drone is None:
            continue
        start, duration = wire["start_times"][home], wire["durations"][home]
        rows = ([(0.0, *source[drone]), (start, *source[drone])] + [tuple(r) for r in wire["inner_points"][home]]
                + [(start + duration, *target[home])])
        out.append((drone, home, np.array(rows, dtype=float)))
    return out


def closest_approach(a, b):
    """Exact closest approach of two LINEAR keyframe tracks, each held before and after."""
    times = np.unique(np.concatenate([a[:, 0], b[:, 0]]))

    def at(track):
        return np.stack([np.interp(times, track[:, 0], track[:, c]) for c in (1, 2, 3)], axis=1)

    r = at(a) - at(b)
    d = np.diff(r, axis=0)
    dd = (d * d).sum(axis=1)
    tau = np.clip(-(r[:-1] * d).sum(axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return min(np.linalg.norm(r[:-1] + tau[:, None] * d, axis=1).min(initial=np.inf), np.linalg.norm(r, axis=1).min())


def check_plan(plan, source, target, distance, vxy, vz, accel):
    """Every drone within the limits from its start; per pair of drones the closest approach against
    what it must keep (the distance, or its start or end distance where less): the least margin
    (approach less that; the planner keeps it to ``TOLERANCE_M``, rounding), and the least approach."""
    flights = tracks(plan, source, target)
    margin, least = np.inf, np.inf
    for x in range(len(flights)):
        di, hi, a = flights[x]
        assert np.allclose(a[0, 1:], source[di]) and np.allclose(a[-1, 1:], target[hi])
        assert np.all(np.diff(a[:, 0]) >= 0)
        moving = a[1:]  # from the start on
        dt = np.diff(moving[:, 0])
        v = np.diff(moving[:, 1:], axis=0) / np.where(dt > 0, dt, 1.0)[:, None]
        assert np.all(dt[np.linalg.norm(np.diff(moving[:, 1:], axis=0), axis=1) > 0] > 0)
        assert np.hypot(v[:, 0], v[:, 1]).max(initial=0) <= vxy * (1 + 1e-9)
        assert np.abs(v[:, 2]).max(initial=0) <= vz * (1 + 1e-9)
        padded = np.vstack([np.zeros(3), v, np.zeros(3)])
        half = np.concatenate([[0.0], dt, [0.0]]) / 2
        span = half[:-1] + half[1:]
        change = np.linalg.norm(np.diff(padded, axis=0), axis=1)
        assert (change[span > 0] / span[span > 0]).max(initial=0) <= accel * (1 + 1e-6)
        for y in range(x + 1, len(flights)):
            dj, hj, b = flights[y]
            keep = min(distance, np.linalg.norm(source[di] - source[dj]), np.linalg.norm(target[hi] - target[hj]))
            gap = closest_approach(a, b)
            least = min(least, gap)
            margin = min(margin, gap - keep)
    return margin, least


def point_segment(x, a, b):
    d = b - a
    dd = (d * d).sum(axis=1)
    t = np.clip(((x - a) * d).sum(axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * d - x, axis=1)


def segment_distance(p0, p1, q0, q1):
    """Distance of segments (rows): the least of a convex quadratic over the unit square, on one of
    its four edges (a point against a segment) or at the inner critical point."""
    best = np.minimum.reduce([point_segment(p0, q0, q1), point_segment(p1, q0, q1), point_segment(q0, p0, p1),
                              point_segment(q1, p0, p1)])
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, b, c = (d1 * d1).sum(axis=1), (d1 * d2).sum(axis=1), (d2 * d2).sum(axis=1)
    e, f = (d1 * r).sum(axis=1), (d2 * r).sum(axis=1)
    den = a * c - b * b
    ok = den > 1e-12 * a * c
    s = (b * f - c * e) / np.where(ok, den, 1.0)
    t = (a * f - b * e) / np.where(ok, den, 1.0)
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    inner = np.linalg.norm(r + s[:, None] * d1 - t[:, None] * d2, axis=1)
    return np.where(inside, np.minimum(best, inner), best)


def brute_close_pieces(offsets, positions, limit):
    """Every pair of pieces of two drones closer than ``limit``: (distance, drone i < j, knots u, w)
    over all pairs (a drone that does not move: its one knot as a point)."""
    owner, u0, u1 = [], [], []
    for i in range(len(offsets) - 1):
        a, b = offsets[i], offsets[i + 1]
        knots = [a] if b - a == 1 else range(a, b - 1)
        for k in knots:
            owner.append(i)
            u0.append(k)
            u1.append(k if b - a == 1 else k + 1)
    owner, u0, u1 = map(np.array, (owner, u0, u1))
    x, y = np.triu_indices(owner.size, 1)
    other = owner[x] != owner[y]
    x, y = x[other], y[other]
    gap = segment_distance(positions[u0[x]], positions[u1[x]], positions[u0[y]], positions[u1[y]])
    near = gap < limit
    return gap[near], owner[x][near], owner[y][near], u0[x][near], u0[y][near]


def bench_like(n):
    """bench_serve's plan-smart-rth request: a sphere shell in the sky to a 3 m home grid, in order."""
    home = grid_formation(n, columns=int(math.ceil(math.sqrt(n))), spacing_m=3.0).offsets + [0.0, 0.0, 10.0]
    radius = max(15.0, 1.2 * math.sqrt(n))
    return sphere_formation(n, radius_m=radius).offsets + [0.0, 0.0, 60.0 + radius], home


@st.composite
def returns(draw, most=9):
    """A return to home: sources in a box over the homes, low and narrow (paths that cross) or high and
    wide, some straight above, below or at their home; homes on a jittered grid (some tighter than
    the distance); limits; a far offset or a wide spread."""
    n = draw(st.integers(1, most) | st.integers(most // 2, most))
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    distance = draw(st.floats(0.8, 4.0))
    spacing = distance * draw(st.sampled_from([0.7, 1.0, 1.4, 2.5]))
    spread = draw(st.sampled_from([1.0, 1.0, 1.0, 50.0, 3000.0]))
    offset = draw(st.sampled_from([0.0, 0.0, 1e4, -2e5]))
    columns = max(1, int(math.ceil(math.sqrt(n))))
    k = np.arange(n)
    target = np.column_stack([(k % columns) * spacing, (k // columns) * spacing, np.zeros(n)])
    target[:, :2] += rng.uniform(-0.1, 0.1, (n, 2)) * spacing
    target[:, :2] *= spread
    width, height = draw(st.sampled_from([0.2, 0.5, 1.0])), draw(st.sampled_from([0.6, 2.0, 6.0]))
    source = np.column_stack([rng.uniform(-1, 1, (n, 2)) * columns * spacing * spread * width + target[:, :2].mean(0),
                              rng.uniform(1, 2, n) * height * distance])
    for i in range(n):
        kind = rng.integers(0, 8)
        if kind == 0:
            source[i, :2] = target[i, :2]  # straight above
        elif kind == 1:
            source[i] = target[i]  # already home
        elif kind == 2:
            source[i] = target[i] + [0.0, 0.0, -distance * 2]  # straight below
    source += [offset, -offset, 0.0]
    target += [offset, -offset, 0.0]
    vxy, vz, accel = draw(st.floats(1.0, 10.0)), draw(st.floats(0.5, 4.0)), draw(st.floats(0.5, 6.0))
    return source, target, distance, vxy, vz, accel


def plan_or_none(source, target, distance, vxy, vz, accel, **extra):
    try:
        return plan_smart_rth(source, target, max_velocity_xy_mps=vxy, max_velocity_z_mps=vz,
                              max_acceleration_mps2=accel, min_distance_m=distance, **extra)
    except ValueError as error:  # a cycle of sources on each other's paths, refused rather than returned
        assert "no collision-free schedule found" in str(error)
        return None


# ----------------------------------------------------------------------------------------- the guarantee


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(returns())
def test_every_pair_keeps_its_distance_in_continuous_time_within_the_limits(case):
    source, target, distance, vxy, vz, accel = case
    plan = plan_or_none(source, target, distance, vxy, vz, accel)
    if plan is None:
        return
    margin, least = check_plan(plan, source, target, distance, vxy, vz, accel)
    assert margin >= -KEPT
    assert plan.clearance_m == pytest.approx(min(distance, least), abs=1e-9)  # the final check saw the closest
    assert plan.max_speed_xy_mps <= vxy * (1 + 1e-9) and plan.max_speed_z_mps <= vz * (1 + 1e-9)  # to rounding
    assert plan.max_acceleration_mps2 <= accel * (1 + 1e-6)
    assert plan.total_duration_s == pytest.approx(max(np.add(plan.start_times_s, plan.durations_s)))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(returns(most=12))
def test_the_pair_finder_finds_every_close_pair_of_pieces(case):
    """Against brute force over all pairs of pieces: every pair closer than the distance is among the
    candidates, nothing farther (rounding aside), each drone pair once and its codes sorted, once."""
    source, target, distance, vxy, vz, accel = case
    _, vertex_offsets, offsets, times, positions, vertex_knots = drone_paths(
        source, target, vxy, vz, accel, distance, return_home.KNOT_INTERVAL_S)
    first, second, pp_offsets, pp_a, pp_b = close_path_pairs(times, positions, offsets, vertex_knots, vertex_offsets,
                                                             distance, 10 ** 9)
    found_pairs = set(zip(first.tolist(), second.tolist()))
    assert len(found_pairs) == first.size and np.all(first < second)
    assert np.all(np.diff(first.astype(np.int64) * len(source) + second) > 0)  # sorted
    found_pieces = set()
    for k in range(first.size):
        rows = slice(pp_offsets[k], pp_offsets[k + 1])
        codes = list(zip(pp_a[rows].tolist(), pp_b[rows].tolist()))
        assert codes == sorted(set(codes))
        found_pieces |= {(knot_of(offsets, first[k], a), knot_of(offsets, second[k], b)) for a, b in codes
                         if a >= 0 and b >= 0}
    slack = 1e-7 * (1 + np.abs(positions).max() * 1e-6)
    gap, i, j, u, w = brute_close_pieces(offsets, positions, distance + slack)
    sure = gap < distance - slack
    assert set(zip(i[sure].tolist(), j[sure].tolist())) <= found_pairs <= set(zip(i.tolist(), j.tolist()))
    moving = (np.diff(offsets)[i] > 1) & (np.diff(offsets)[j] > 1)
    assert set(zip(u[sure & moving].tolist(), w[sure & moving].tolist())) <= found_pieces
    assert found_pieces <= set(zip(u[moving].tolist(), w[moving].tolist()))


def test_a_hundred_drones_from_a_sphere_to_a_tight_grid_brute_force():
    source, target = bench_like(100)
    rng = np.random.default_rng(3)
    source = source[rng.permutation(100)]
    plan = plan_smart_rth(source, target, min_distance_m=3.0, **LIMITS)
    margin, least = check_plan(plan, source, target, 3.0, 8.0, 3.0, 4.0)
    assert margin >= -KEPT and plan.clearance_m == pytest.approx(min(3.0, least), abs=1e-9)
    assert plan.candidate_pairs > 100  # paths that cross: a real schedule, not all at once
    assert np.count_nonzero(plan.start_times_s) > 50


def test_homes_closer_than_the_distance_keep_their_own_distance_and_optimal_matching():
    home = grid_formation(24, columns=6, spacing_m=1.5).offsets  # tighter than 2.5 m
    source = np.random.default_rng(8).uniform(-8, 8, (20, 3)) * [1, 1, 0.2] + [0, 0, 12]
    plan = plan_smart_rth(source, home, min_distance_m=2.5, matching="optimal", **LIMITS)
    assert sorted(d for d in plan.mapping if d is not None) == list(range(20))
    assert [plan.durations_s[j] for j, d in enumerate(plan.mapping) if d is None] == [0.0] * 4
    margin, least = check_plan(plan, source, home, 2.5, 8.0, 3.0, 4.0)
    assert margin >= -KEPT and least < 2.5  # held to the homes' own 1.5 m at the end


def test_still_vertical_and_single_drones():
    one = plan_smart_rth([[0.0, 0.0, 5.0]], [[3.0, 4.0, 0.0]], min_distance_m=2.0, **LIMITS)
    assert one.start_times_s.tolist() == [0.0] and one.clearance_m == 2.0 and one.candidate_pairs == 0
    source = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 20.0], [8.0, 0.0, -6.0], [0.0, 8.0, 9.0]])
    target = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [8.0, 0.0, 0.0], [4.0, 0.5, 1.0]])
    plan = plan_smart_rth(source, target, min_distance_m=3.0, **LIMITS)
    assert plan.durations_s[0] == 0.0 and plan.inner_points()[0] == []  # already home
    assert all(abs(r[1] - 4.0) < 1e-12 and abs(r[2]) < 1e-12 for r in plan.inner_points()[1])  # straight down
    assert all(r[3] <= 0.0 + 1e-12 for r in plan.inner_points()[2])  # straight up, below its home
    margin, _ = check_plan(plan, source, target, 3.0, 8.0, 3.0, 4.0)
    assert margin >= -KEPT


def test_sources_on_each_others_paths_both_ways_are_refused_not_returned():
    with pytest.raises(ValueError, match="no collision-free schedule found: the drones going to homes 0 and 1"):
        plan_smart_rth([[0.0, 0.0, 3.0], [10.0, 0.0, 3.0]], [[20.0, 0.0, 0.0], [-10.0, 0.0, 0.0]],
                       min_distance_m=2.0, max_velocity_xy_mps=4.0, max_velocity_z_mps=2.0, max_acceleration_mps2=3.0)


def test_a_cycle_the_order_cannot_break_is_repaired():
    """Found by search: one drone has no start left until the scheduled drones in its way are taken
    out, it is placed, and they are put back; pinned from the planner before the rewrite."""
    source = np.array([[-4.17, -1.796, 1.94], [2.663, 0.367, 0.745], [3.946, 4.057, 1.112], [-0.856, 1.073, 1.927]])
    target = np.array([[-0.551, 1.384, 0.0], [-4.284, -3.889, 0.0], [-0.382, 2.627, 0.0], [-0.361, 4.304, 0.0]])
    plan = plan_smart_rth(source, target, min_distance_m=2.852, max_velocity_xy_mps=4.0, max_velocity_z_mps=2.0,
                          max_acceleration_mps2=3.0)
    assert plan.start_times_s.tolist() == [0.0, 0.7766834311202624, 1.0982438830581251, 0.0]
    assert plan.clearance_m == 1.25443612830626  # where sources or homes are closer than the distance
    margin, _ = check_plan(plan, source, target, 2.852, 4.0, 2.0, 3.0)
    assert margin >= -KEPT


def test_too_many_close_pieces_are_refused_before_planning(monkeypatch):
    monkeypatch.setattr(return_home, "MAX_CANDIDATE_PIECE_PAIRS", 50)
    source, target = bench_like(60)
    with pytest.raises(ValueError, match="pass too close together to plan .* at most 50"):
        plan_smart_rth(source, target, min_distance_m=3.0, **LIMITS)


# ----------------------------------------------------------------------------------------- the same plan as before


def test_the_plan_is_the_one_the_grid_scan_planner_gave():
    """Pinned from the planner before the pair finder was rewritten (its grid scan of 2·distance
    chunks): the same pairs, start times, durations and knots, to the last digit."""
    source, target = bench_like(400)
    plan = plan_smart_rth(source, target, min_distance_m=3.0, **LIMITS)
    assert plan.candidate_pairs == 10828 and plan.knot_times_s.size == 7058
    assert plan.total_duration_s == 69.04455680467814 and plan.clearance_m == 2.9999999994996975
    assert float(plan.start_times_s.sum()) == 4901.692514921072
    assert float(plan.durations_s.sum()) == 10533.721255232253
    assert plan.start_times_s[[0, 57, 199, 313, 399]].tolist() == [0.0, 4.161182537068144, 22.52014064131736, 0.0,
                                                                   27.31525010131812]
    assert np.count_nonzero(plan.start_times_s == 0.0) == 59


def test_threads_do_not_change_the_plan():
    source, target = bench_like(300)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        alone = plan_smart_rth(source, target, min_distance_m=3.0, **LIMITS)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        together = plan_smart_rth(source, target, min_distance_m=3.0, **LIMITS)
    finally:
        numba.set_num_threads(threads)
    assert alone.to_wire() == together.to_wire() and alone.candidate_pairs == together.candidate_pairs


def test_timeline_clearance_is_the_exact_closest_approach():
    a = np.array([[0.0, 0.0, 0.0, 0.0], [2.0, 4.0, 0.0, 0.0]])
    b = np.array([[0.0, 4.0, 1.0, 0.0], [2.0, 0.0, 1.0, 0.0]])
    assert timeline_clearance(a[:, 0], a[:, 1:], 0.0, b[:, 0], b[:, 1:], 0.0) == pytest.approx(1.0)
    late = timeline_clearance(a[:, 0], a[:, 1:], 0.0, b[:, 0], b[:, 1:], 5.0)  # b waits at its start
    assert late == pytest.approx(closest_approach(a, np.vstack([[0.0, 4.0, 1.0, 0.0], b + [5.0, 0, 0, 0]])))
