"""``simulate(scenario) -> SimResult``: the only loop over time.

Per integration step ``dt_s``: the leader's state comes from its plan; every control period
``control_period_s`` (a multiple of ``dt_s``) the slot targets ``p_L + v_L·Δt + R·d_j`` are
computed, followers are (re)assigned with Kuhn–Munkres, and the control law gives accelerations
that are held until the next control step (zero-order hold); the point masses are integrated
exactly for that constant acceleration. Drone 0 is the leader; drones 1..N-1 are followers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from .actuators import thrust_vector
from .assignment import Assignment, assign, cost_matrix
from .control import BrakingGains, VehicleParams, braking_law, paper_law
from .dynamics import SwarmState, step
from .formations import Formation, heading_yaw, slot_positions
from .leader import LeaderPlan, plan_leader
from .scenario import Scenario, make_formation

__all__ = ["SimResult", "SimulationError", "simulate"]

_PDIST_MAX_DRONES = 400  # above this, a k-d tree finds close pairs faster than all distances


class SimulationError(RuntimeError):
    """The simulation cannot go on (for example its state turned non-finite)."""


@dataclass(frozen=True, eq=False)
class SimResult:
    """Histories of one run, recorded every ``scenario.record_period_s``.

    Attributes
    ----------
    time : (T,) — s
    position, velocity, accel : (T, N, 3) — m, m/s, m/s^2, world frame; drone 0 is the leader
    thrust : (T, N, 3) — N, world frame (includes m·g along z with gravity compensation)
    slot_of : (T, N) int — follower's slot in the active formation; -1 for the leader and spares
    slot_position : (T, N, 3) — m, world: the assigned slot *now* (NaN for the leader and spares)
    formation_index : (T,) int — index into ``formation_names`` of the active formation
    phases : list of (formation name, start_s)
    slot_changes : (K, 4) float — rows ``(t_s, drone, old_slot, new_slot)`` after the first assignment
    assignment_solve_s : (S,) — wall seconds of each assignment solve
    min_separation_m, min_separation_at_s : closest approach of any two drones (every dt step)
    close_pairs : (P, 2) int — distinct pairs that came closer than ``safety_distance_m``
    path_length_m : (N,) — m, distance flown by each drone
    """

    scenario: Scenario
    leader_plan: LeaderPlan
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray
    thrust: np.ndarray
    slot_of: np.ndarray
    slot_position: np.ndarray
    formation_index: np.ndarray
    formation_names: list
    phases: list
    slot_changes: np.ndarray
    assignment_solve_s: np.ndarray
    min_separation_m: float
    min_separation_at_s: float
    close_pairs: np.ndarray
    path_length_m: np.ndarray
    wall_time_s: float = 0.0
    completed: bool = True
    extra: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The summary contract (what ``summary.json`` holds); see :func:`swarmshape.metrics.summarize`."""
        from .metrics import summarize

        return summarize(self)


class _Separation:
    """Running closest approach and the set of pairs closer than the safety distance."""

    def __init__(self, n: int, safety_m: float):
        self.n, self.safety_m = n, safety_m
        self.minimum, self.at_s = math.inf, math.nan
        self.pairs: set[tuple[int, int]] = set()
        if n <= _PDIST_MAX_DRONES:
            self._rows, self._cols = np.triu_indices(n, k=1)

    def update(self, position: np.ndarray, t: float):
        if self.n <= _PDIST_MAX_DRONES:
            distances = pdist(position)
            k = int(np.argmin(distances))
            closest = float(distances[k])
            close = np.nonzero(distances < self.safety_m)[0]
            if close.size:
                self.pairs.update(zip(self._rows[close].tolist(), self._cols[close].tolist()))
        else:
            tree = cKDTree(position)
            nearest, _ = tree.query(position, k=2)
            closest = float(nearest[:, 1].min())
            if closest < self.safety_m:
                self.pairs.update(tree.query_pairs(self.safety_m))
        if closest < self.minimum:
            self.minimum, self.at_s = closest, t

    def close_pairs(self) -> np.ndarray:
        return np.array(sorted(self.pairs), dtype=np.int64).reshape(-1, 2)


class _Assigner:
    """The assignment policy: when to solve, warm starts, hysteresis, and the slot-change log."""

    def __init__(self, config, n_followers: int):
        self.config = config
        self.previous: Assignment | None = None  # for warm starts
        self.slot_of = np.full(n_followers, -1, dtype=np.int64)
        self.formation_name: str | None = None
        self.changes: list[tuple[float, int, int, int]] = []
        self.solve_seconds: list[float] = []

    def update(self, t, formation_name, positions, targets):
        changed_formation = formation_name != self.formation_name
        if not changed_formation and self.config.policy == "on_change":
            return self.slot_of
        warm = None if changed_formation else self.previous
        start = time.perf_counter()
        result = assign(positions, targets, objective=self.config.objective,
                        transform=self.config.transform, warm_start=warm)
        self.solve_seconds.append(time.perf_counter() - start)
        new = result.slot_of
        if not changed_formation and self.config.hysteresis_m > 0:
            costs = cost_matrix(positions, targets, result.objective)
            held = self.slot_of >= 0
            old_cost = costs[np.nonzero(held)[0], self.slot_of[held]].sum()
            if result.cost > old_cost - self.config.hysteresis_m:
                new = self.slot_of
        if self.formation_name is not None:
            moved = np.nonzero(new != self.slot_of)[0]
            self.changes.extend((t, int(i) + 1, int(self.slot_of[i]), int(new[i])) for i in moved)
        self.previous, self.slot_of, self.formation_name = result, new.copy(), formation_name
        return self.slot_of


def _active_formation(events, t, initial):
    name = initial
    for event in events:
        if event.at_s <= t + 1e-9:
            name = event.formation
    return name


def _initial_followers(scenario, formation: Formation, plan: LeaderPlan, rng):
    p_leader, v_leader, _ = plan.state(0.0)
    n = scenario.n_followers
    if scenario.swarm.initial == "cloud":
        position = p_leader + scenario.swarm.initial_spread_m * rng.standard_normal((n, 3))
    else:
        slots = slot_positions(formation, p_leader, v_leader, 0.0, _yaw(scenario, scenario.formation, v_leader, 0.0))
        position = slots[:n] + scenario.swarm.initial_spread_m * rng.standard_normal((n, 3))
    return position, np.tile(v_leader, (n, 1))


def _yaw(scenario, formation_name, v_leader, previous_yaw):
    config = scenario.formations[formation_name]
    if config.frame == "world":
        return math.radians(config.yaw_deg)
    return heading_yaw(v_leader, previous_yaw)


def plan_for(scenario: Scenario) -> LeaderPlan:
    """The leader's plan: start and target velocities point along start -> target."""
    leader = scenario.leader
    start, target = np.array(leader.start_m, float), np.array(leader.target_m, float)
    direction = (target - start) / np.linalg.norm(target - start)
    return plan_leader(start, leader.start_speed_mps * direction, target, leader.target_speed_mps * direction,
                       max_accel_mps2=leader.max_accel_mps2, arrival_s=leader.arrival_s)


def simulate(scenario: Scenario, *, progress=None) -> SimResult:
    """Run ``scenario`` and return its histories.

    Parameters
    ----------
    scenario : Scenario
    progress : callable(done_s, total_s), optional
        Called about 200 times during the run (for a progress bar).
    """
    wall_start = time.perf_counter()
    assign(np.zeros((2, 3)), np.eye(3)[:2])  # load the compiled solver so solve times exclude it
    rng = np.random.default_rng(scenario.seed)
    plan = plan_for(scenario)
    n, n_followers = scenario.swarm.n_drones, scenario.n_followers
    formations = {name: make_formation(cfg, n_followers, name) for name, cfg in scenario.formations.items()}
    names = list(formations)
    events = sorted(scenario.events, key=lambda e: e.at_s)
    vehicle = VehicleParams(scenario.vehicle.mass_kg, scenario.vehicle.max_accel_mps2, scenario.vehicle.max_speed_mps)
    gains = BrakingGains(scenario.control.position_gain_per_s, scenario.control.velocity_gain_per_s,
                         scenario.control.braking_fraction)
    lookahead = scenario.assignment.lookahead_s

    dt = scenario.dt_s
    n_steps = int(round(scenario.duration_s / dt))
    control_every = max(1, int(round(scenario.control_period_s / dt)))
    record_every = max(1, int(round(scenario.record_period_s / dt)))
    n_records = n_steps // record_every + 1
    hist = {key: np.empty((n_records, n, 3)) for key in ("position", "velocity", "accel", "thrust", "slot_position")}
    hist_slot = np.empty((n_records, n), dtype=np.int64)
    hist_time = np.empty(n_records)
    hist_formation = np.empty(n_records, dtype=np.int64)

    position, velocity = _initial_followers(scenario, formations[scenario.formation], plan, rng)
    state = SwarmState(0.0, position, velocity)
    assigner = _Assigner(scenario.assignment, n_followers)
    separation = _Separation(n, scenario.safety_distance_m)
    path_length = np.zeros(n)
    phases, yaw, formation_name = [], 0.0, None
    accel_followers = np.zeros((n_followers, 3))
    slot_now = np.full((n_followers, 3), np.nan)
    all_position = np.empty((n, 3))
    previous_position = None
    report_every = max(1, n_steps // 200)

    for k in range(n_steps + 1):
        t = k * dt
        p_leader, v_leader, a_leader = plan.state(t)
        if k % control_every == 0:
            active = _active_formation(events, t, scenario.formation)
            if active != formation_name:
                phases.append((active, t))
            formation_name = active
            formation = formations[active]
            yaw = _yaw(scenario, active, v_leader, yaw)
            targets = slot_positions(formation, p_leader, v_leader, lookahead, yaw)
            slot_of = assigner.update(t, active, state.position, targets)
            has_slot = slot_of >= 0
            slots_here = slot_positions(formation, p_leader, v_leader, 0.0, yaw)
            slot_now = np.where(has_slot[:, None], slots_here[np.maximum(slot_of, 0)], np.nan)
            if scenario.control.law == "paper":
                goal = np.where(has_slot[:, None], targets[np.maximum(slot_of, 0)],
                                state.position + v_leader * lookahead)
                accel_followers = paper_law(state.position, state.velocity, goal, lookahead, vehicle)
            else:
                goal = np.where(has_slot[:, None], slot_now, state.position)
                accel_followers = braking_law(state.position, state.velocity, goal, v_leader, a_leader, vehicle, gains)
        all_position[0], all_position[1:] = p_leader, state.position
        separation.update(all_position, t)
        if previous_position is not None:
            path_length += np.linalg.norm(all_position - previous_position, axis=1)
        previous_position = all_position.copy()
        if k % record_every == 0:
            r = k // record_every
            if not np.isfinite(state.position).all() or not np.isfinite(state.velocity).all():
                bad = int(np.argmin(np.isfinite(state.position).all(axis=1) & np.isfinite(state.velocity).all(axis=1)))
                raise SimulationError(f"state of drone {bad + 1} became non-finite at t = {t:.3f} s")
            accel_all = np.vstack([a_leader[None], accel_followers])
            hist_time[r] = t
            hist["position"][r] = all_position
            hist["velocity"][r, 0], hist["velocity"][r, 1:] = v_leader, state.velocity
            hist["accel"][r] = accel_all
            hist["thrust"][r] = thrust_vector(accel_all, vehicle.mass_kg, scenario.vehicle.gravity_compensation)
            hist["slot_position"][r, 0], hist["slot_position"][r, 1:] = np.nan, slot_now
            hist_slot[r, 0], hist_slot[r, 1:] = -1, assigner.slot_of
            hist_formation[r] = names.index(formation_name)
        if progress is not None and k % report_every == 0:
            progress(t, scenario.duration_s)
        if k == n_steps:
            break
        state = step(state, accel_followers, dt, vehicle.max_speed_mps)

    return SimResult(
        scenario=scenario, leader_plan=plan, time=hist_time, position=hist["position"], velocity=hist["velocity"],
        accel=hist["accel"], thrust=hist["thrust"], slot_of=hist_slot, slot_position=hist["slot_position"],
        formation_index=hist_formation, formation_names=names, phases=phases,
        slot_changes=np.array(assigner.changes, dtype=float).reshape(-1, 4),
        assignment_solve_s=np.array(assigner.solve_seconds), min_separation_m=separation.minimum,
        min_separation_at_s=separation.at_s, close_pairs=separation.close_pairs(), path_length_m=path_length,
        wall_time_s=time.perf_counter() - wall_start,
    )
