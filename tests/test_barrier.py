"""The barrier safety filter (swarmshape.safety.barrier): the authority it plans with lies inside the
thrust cone, its one-hold theorem holds on states drawn at the barriers' edge, each drone's problem is
solved exactly (against Clarabel), and in a run it keeps drones apart where no filter does not."""

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmshape.model import ScenarioError, scenario_from_dict
from swarmshape.safety import Authority, BarrierFilter
from swarmshape.safety.barrier_kernels import TOLERANCE_M, holds, least_accels
from swarmshape.safety.filter_log import StallWatch, sideways
from swarmshape.sim.dynamics import ThrustCone

G = 9.80665  # the simulator's
TILT, F_MIN, F_MAX, LIMIT = math.radians(45.0), 2.0, 360.0, 7.81
AUTHORITY = Authority.from_cone(TILT, F_MIN, F_MAX, LIMIT, G)
D_S, HOLD = 5.0, 0.05
FENCE = 2.0  # m: the property test's fence, [-2, 32] m in x and y


def test_braking_authority_follows_from_the_cone():
    slope = math.tan(TILT) * math.cos(math.pi / 16)
    expected = min(G * math.sin(math.atan(slope)), G - F_MIN, LIMIT)
    assert AUTHORITY.braking_mps2 == pytest.approx(expected) and AUTHORITY.braking_mps2 == pytest.approx(6.867, abs=1e-3)
    # every direction at a_b lies in the polytope, and the polytope lies in the real thrust cone
    rng = np.random.default_rng(0)
    directions = rng.standard_normal((5000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    assert AUTHORITY.contains(AUTHORITY.braking_mps2 * directions * (1 - 1e-9)).all()
    assert not AUTHORITY.contains(1.05 * AUTHORITY.braking_mps2 * directions).all()
    inside = rng.uniform(-12, 12, (200000, 3))
    inside = inside[AUTHORITY.contains(inside)]
    force = inside + [0, 0, G]
    tilt = np.arccos(force[:, 2] / np.linalg.norm(force, axis=1))
    assert (tilt <= TILT + 1e-9).all() and (force[:, 2] >= F_MIN - 1e-9).all()
    assert (np.linalg.norm(force, axis=1) <= F_MAX).all()
    assert np.linalg.norm(inside, axis=1).max() <= AUTHORITY.largest_mps2 + 1e-9


def test_the_filter_plans_with_the_simulators_cone():
    cone = ThrustCone(TILT, F_MIN, F_MAX)
    from swarmshape.sim.dynamics.attitude_control import project_to_thrust_cone

    rng = np.random.default_rng(1)
    points = rng.uniform(-10, 10, (20000, 3))
    points = points[AUTHORITY.contains(points)]
    projected, cut = project_to_thrust_cone(points, cone.max_tilt_rad, cone.min_specific_force_mps2,
                                            cone.max_specific_force_mps2, G)
    assert not cut.any() and np.allclose(projected, points)  # a filtered command flies unchanged


def test_least_relative_acceleration_is_the_least_that_holds():
    rng = np.random.default_rng(2)
    gap, rate = rng.uniform(0, 6, 400), rng.uniform(-12, 6, 400)
    n = gap.size
    least = least_accels(gap, rate, np.full(n, 13.7), np.full(n, 0.01), np.full(n, -22.0), np.full(n, 22.0), HOLD)
    for k in np.nonzero(np.isfinite(least))[0]:
        assert holds(gap[k], rate[k], least[k], 13.7, 0.01, HOLD)
        assert not holds(gap[k], rate[k], least[k] - 1e-6, 13.7, 0.01, HOLD)
    assert np.isinf(least).any() and np.isfinite(least).any()


def _barrier_min(position, velocity, floor_m, scale=1.0):
    """The least barrier of a state; pairs in the downwash metric of vertical scale ``scale``."""
    metric = np.array([1.0, 1.0, 1.0 / scale])
    gap = (position * metric)[None] - (position * metric)[:, None]
    distance = np.linalg.norm(gap, axis=2)
    upper = np.triu_indices(len(position), 1)
    relative = (velocity * metric)[None] - (velocity * metric)[:, None]
    rate = np.einsum("ijk,ijk->ij", relative, gap) / np.maximum(distance, 1e-12)
    braking = AUTHORITY.braking_mps2 * min(1.0, 1.0 / scale)
    pairs = distance - D_S - np.maximum(0, -rate) ** 2 / (2 * 2 * braking)
    floor = position[:, 2] - floor_m - np.maximum(0, -velocity[:, 2]) ** 2 / (2 * AUTHORITY.up_mps2)
    fence = [sign * (position[:, axis] - wall) - np.maximum(0, -sign * velocity[:, axis]) ** 2 / (2 * AUTHORITY.braking_mps2)
             for axis, sign, wall in ((0, 1, -FENCE), (0, -1, FENCE + 30), (1, 1, -FENCE), (1, -1, FENCE + 30))]
    return min(pairs[upper].min(), floor.min(), np.min(fence))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 14), box=st.floats(6.0, 30.0),  # inside the fence
       speed=st.floats(0.5, 15.0), nominal_scale=st.floats(0.0, 20.0), scale=st.sampled_from([1.0, 3.0, 0.5]))
def test_one_hold_under_the_filter_keeps_every_barrier(seed, n, box, speed, nominal_scale, scale):
    """The theorem: from any state with every barrier >= 0, a feasible step keeps every pair >= D_s
    apart (in the downwash metric of vertical scale ``scale``) and every drone above the floor for
    the whole hold, and ends with every barrier >= 0."""
    rng = np.random.default_rng(seed)
    position = rng.uniform(0, box, (n, 3))
    if _barrier_min(position, np.zeros_like(position), 0.0, scale) < 0:
        return  # spawned too close: not a state of the theorem
    direction = rng.standard_normal((n, 3)) * speed
    low, high = 0.0, 1.0  # the largest scaling of the velocities that keeps every barrier: the edge
    if _barrier_min(position, direction, 0.0, scale) < 0:
        for _ in range(40):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if _barrier_min(position, mid * direction, 0.0, scale) >= 0 else (low, mid)
    else:
        low = 1.0
    velocity = low * direction
    nominal = nominal_scale * rng.standard_normal((n, 3))
    fence = (-FENCE, FENCE + 30, -FENCE, FENCE + 30)
    step = BarrierFilter(D_S, HOLD, AUTHORITY, floor_m=0.0, fence_m=fence, vertical_scale=scale).apply(
        position, velocity, nominal, np.ones(n, bool))
    if step.infeasible.size:
        return  # a conflict: recorded by the filter, outside the theorem
    assert AUTHORITY.contains(step.accel).all()
    times = np.linspace(0.0, HOLD, 201)[:, None, None]
    path = position + velocity * times + 0.5 * step.accel * times ** 2
    scaled = path * [1.0, 1.0, 1.0 / scale]
    distance = np.linalg.norm(scaled[:, None] - scaled[:, :, None], axis=3)
    upper = np.triu_indices(n, 1)
    slack = 2 * TOLERANCE_M  # the barriers hold to a nanometre, and rounding
    assert distance[:, upper[0], upper[1]].min() >= D_S - slack
    assert path[:, :, 2].min() >= -slack
    assert path[:, :, :2].min() >= -FENCE - slack and path[:, :, :2].max() <= FENCE + 30 + slack
    assert _barrier_min(path[-1], velocity + step.accel * HOLD, 0.0, scale) >= -slack


def test_each_drones_problem_is_solved_exactly():
    clarabel = pytest.importorskip("clarabel")
    from scipy import sparse

    rng = np.random.default_rng(5)
    n = 60
    position = rng.uniform(0, 40, (n, 3)) + [0, 0, 2]
    velocity = rng.normal(0, 4, (n, 3))
    nominal = rng.normal(0, 6, (n, 3))
    movable = np.ones(n, bool)
    movable[0] = False
    centre, spread = np.zeros((n, 3)), np.zeros(n)
    centre[0], spread[0] = [1.0, 0.0, 0.5], 0.3
    barrier = BarrierFilter(D_S, HOLD, AUTHORITY, floor_m=0.0, ceiling_m=60.0)
    step = barrier.apply(position, velocity, nominal, movable, centre, spread)
    walls, pairs = barrier.constraint_rows(position, velocity, movable, centre, spread)
    drones = np.concatenate([walls[0], pairs[0]])
    rows, bounds = np.vstack([walls[1], pairs[1]]), np.concatenate([walls[2], pairs[2]])
    checked = 0
    for i in np.nonzero(movable)[0]:
        if i in step.infeasible:
            continue
        mine = drones == i
        a_rows = np.vstack([AUTHORITY.rows, rows[mine]])
        b = np.concatenate([AUTHORITY.bounds, bounds[mine]])
        settings_ = clarabel.DefaultSettings()
        settings_.verbose, settings_.tol_gap_abs, settings_.tol_gap_rel, settings_.tol_feas = False, 1e-12, 1e-12, 1e-12
        solver = clarabel.DefaultSolver(sparse.csc_matrix(2 * np.eye(3)), -2 * nominal[i], sparse.csc_matrix(a_rows), b,
                                        [clarabel.NonnegativeConeT(len(b))], settings_)
        solution = solver.solve()
        assert str(solution.status) == "Solved"
        assert np.allclose(step.accel[i], solution.x, atol=1e-6), i
        checked += 1
    assert checked > 40 and step.pairs > 0 and step.changed > 0


def _fly(filter_on: bool, n: int = 8, radius: float = 30.0, seconds: float = 14.0, crowd: float = 4.0, watch=None,
         tie_break: bool = False, final=None):
    """n drones on a circle fly to the antipodal points through the centre (the classic barrier
    benchmark), with a plain PD law; returns the closest approach over the run, m, and the drone-steps
    the filter found infeasible (``watch``: a StallWatch fed every step; ``tie_break``: its stalled
    drones get the sideways preference; ``final``: a list that receives the end distances to the goals)."""
    angles = 2 * np.pi * np.arange(n) / n
    position = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(n, 20.0)])
    goal = position * [-1, -1, 1]
    velocity = np.zeros((n, 3))
    barrier = BarrierFilter(D_S, HOLD, AUTHORITY, floor_m=0.0, crowd=crowd)
    dt, closest, infeasible = 0.01, np.inf, 0
    for k in range(int(seconds / HOLD)):
        command = 0.6 * (goal - position) - 1.6 * velocity
        norm = np.linalg.norm(command, axis=1, keepdims=True)
        command *= np.minimum(1.0, AUTHORITY.braking_mps2 / np.maximum(norm, 1e-12))
        if tie_break:
            command = watch.break_ties(command, goal)
        if filter_on:
            step = barrier.apply(position, velocity, command, np.ones(n, bool))
            command, infeasible = step.accel, infeasible + step.infeasible.size
            if watch is not None:
                watch.update(k * HOLD, np.linalg.norm(goal - position, axis=1), step.held)
        for _ in range(int(round(HOLD / dt))):
            position = position + velocity * dt + 0.5 * command * dt * dt
            velocity = velocity + command * dt
            distance = np.linalg.norm(position[:, None] - position[None], axis=2) + np.eye(n) * 1e9
            closest = min(closest, distance.min())
    if final is not None:
        final.extend(np.linalg.norm(goal - position, axis=1).tolist())
    return closest, infeasible


def test_antipodal_swap_collides_without_the_filter_and_not_with_it():
    unfiltered, _ = _fly(False)
    filtered, infeasible = _fly(True)
    assert unfiltered < 1.0  # they all meet in the middle
    assert infeasible == 0 and filtered >= D_S - 1e-6  # every step feasible: the theorem holds throughout


def test_a_symmetric_deadlock_is_reported_as_stalls():
    watch = StallWatch(8, 5.0, 1.0)
    closest, infeasible = _fly(True, seconds=20.0, watch=watch)
    report = watch.report()
    assert closest >= D_S - 1e-6 and infeasible == 0
    assert report["stalls"] == 8 and all(e["distance_m"] > 30 for e in report["stalled"])  # all stuck, safe
    free = StallWatch(8, 5.0, 1.0)
    free.update(0.0, np.full(8, 40.0), np.zeros(8, bool))
    free.update(10.0, np.full(8, 40.0), np.zeros(8, bool))  # no progress, but nothing held it: not a stall
    assert free.report()["stalls"] == 0


def test_the_sideways_preference_breaks_the_deadlock_and_keeps_every_barrier():
    """The same ring with the tie-break: every stalled drone turns right round its own path; they
    pass one another, all reach their antipodes, and the filter still never lets a pair under D_s."""
    watch, final = StallWatch(8, 5.0, 1.0), []
    closest, infeasible = _fly(True, seconds=60.0, watch=watch, tie_break=True, final=final)
    report = watch.report()
    assert closest >= D_S - 1e-6 and infeasible == 0
    assert report["stalls"] >= 1 and report["resolved"] == report["stalls"] and report["tie_break_drone_steps"] > 0
    assert max(final) < 1.0  # every drone on its goal


def test_sideways_turns_the_correction_right_and_keeps_the_slots_own_motion():
    goal = np.array([[10, 0, 10.0], [5, 5, 10.0], [np.nan] * 3])  # the third has no slot
    accel = np.array([[3.0, 0, 1.0], [1.0, 1.0, 1.0], [2.0, 0, 0]])
    out = sideways(accel, goal, np.array([True, False, True]), turn_deg=90.0)
    np.testing.assert_allclose(out, [[0, -3.0, 1.0], [1, 1, 1], [2.0, 0, 0]], atol=1e-12)  # east's right: south
    slot = np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0]])  # the slot accelerates east: that part stays
    moving = sideways(accel, goal, np.array([True, False, False]), goal_accel=slot)
    np.testing.assert_allclose(moving[0], [1.0 + 2.0 * 0.5, -2.0 * math.sqrt(3) / 2, 1.0], atol=1e-12)


def test_a_crowd_beyond_the_filters_count_is_reported_not_hidden():
    """24 drones through the centre with each pair counting on the whole a_b (crowd 1): one drone
    must brake for several at once and its problem has no solution; the filter says so."""
    closest, infeasible = _fly(True, n=24, crowd=1.0)
    assert infeasible > 0 and closest < D_S


@pytest.mark.parametrize("safety,message", [
    ({"min_altitude_m": 100.0, "max_altitude_m": 50.0}, "min_altitude_m: the floor 100 m must be below the ceiling"),
    ({"geofence_m": [10.0, 0.0, 0.0, 5.0]}, "geofence_m: must be [x_min, x_max, y_min, y_max]"),
    ({"filter": "barriers"}, "filter"),
    ({"max_altitude_m": 1.0}, "safety.max_altitude_m: the ceiling 1 m is below the leader's start_m (z = 5000 m)"),
    ({"geofence_m": [-100.0, 100.0, -100.0, 100.0]}, "safety.geofence_m: [-100.0, 100.0, -100.0, 100.0] does not contain the leader's target_m"),
])
def test_bad_safety_settings_are_one_line(safety, message):
    from swarmshape.model.loading import resolve_scenario

    data = resolve_scenario("exp1").model_dump()
    data["safety"].update(safety)
    with pytest.raises(ScenarioError, match=re.escape(message)) as error:
        scenario_from_dict(data)
    assert "\n" not in str(error.value)


def test_old_reactive_flag_means_the_reactive_filter():
    from swarmshape.model.loading import resolve_scenario

    assert resolve_scenario("exp1").safety.filter == "barrier"
    assert resolve_scenario("exp1", ["safety.reactive=true"]).safety.filter == "reactive"
    assert resolve_scenario("exp1", ["safety.reactive=true", "safety.filter=none"]).safety.filter == "none"


def test_a_stall_in_experiment_1_is_turned_aside_and_the_v_assembles():
    """Seed 81: drone 28 is held behind others for 5 s; turned, it passes and the V forms with every
    step feasible; with ``safety.stall_turn_deg = 0`` the stall is only reported."""
    from swarmshape.model import resolve_scenario
    from swarmshape.sim.loop import simulate

    turned = simulate(resolve_scenario("exp1", ["seed=81"])).summary()
    stalls = turned["safety_filter"]["stalls"]
    assert stalls["stalls"] == 1 and stalls["resolved"] == 1 and stalls["tie_break_drone_steps"] > 0
    assert turned["safety_filter"]["guarantee"] and turned["phases"][0]["assembled_s"] is not None
    reported = simulate(resolve_scenario("exp1", ["seed=81", "safety.stall_turn_deg=0"])).summary()
    assert reported["safety_filter"]["stalls"]["tie_break_drone_steps"] == 0
    assert reported["safety_filter"]["stalls"]["stalls"] == 1
