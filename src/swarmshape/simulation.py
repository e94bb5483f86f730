"""``simulate(scenario) -> SimResult``: the only loop over time.

Per integration step ``dt_s``: the leader's state comes from its plan; every control period
``control_period_s`` (a multiple of ``dt_s``) faults are applied, the followers' estimate of the
leader is updated over the link, the slot targets ``p_L + v_L·Δt + R·d_j`` are computed,
followers are (re)assigned with Kuhn–Munkres, and the control law gives accelerations that are
held until the next control step (zero-order hold) and run through the actuator chain (thrust,
attitude, X-quadrotor rotor speeds, :class:`~swarmshape.actuators.ActuatorLog`); the point masses
are integrated exactly for that constant acceleration plus any wind. Drone 0 starts as the leader.

Spares: when a formation has fewer slots than there are followers (a CSV), parking places
``1.1 · 2√2 R`` apart above the formation (:func:`~swarmshape.transitions.parking_offsets`) are
added as extra targets, so every follower always has a place, the spares hold theirs clear of the
formation, and a loss is a new (square) problem in which the holes are filled. Recorded
``slot_of`` is -1 for a spare; its ``slot_position`` is its parking place.

Failover rule: when the leader is lost, the followers fly on the last leader state they heard for
``faults.failover_delay_s``; then the alive follower closest to the lost leader's last position is
promoted. It takes over the leader's guidance by tracking the leader's planned trajectory with the
follower control law, and the formation is re-generated for one drone fewer around it.
"""

from __future__ import annotations

import math
import time
import numpy as np

from .actuators import GRAVITY_MPS2, ActuatorLog, QuadrotorParams, thrust_vector
from .assignment import assign
from .assigner import Assigner
from .control import BrakingGains, VehicleParams, braking_law, paper_law
from .dynamics import SwarmState, step
from .faults import LeaderLink, Wind, promote_follower, random_losses
from .formations import custom_formation, heading_yaw, slot_positions, yaw_rotation
from .leader import LeaderPlan, plan_leader
from .results import History, SimResult, SimulationError
from .safety import SafetyLimits, SafetyMonitor
from .scenario import Scenario, make_formation
from .reactive import reactive_separation
from .transitions import PARKING_SPACING, parking_offsets, plan_safe_transition

__all__ = ["SimResult", "SimulationError", "simulate", "plan_for"]


def plan_for(scenario: Scenario) -> LeaderPlan:
    """The leader's plan: the start velocity points along start -> target; the target velocity too,
    or horizontally with the same heading (``target_direction = "level"``)."""
    leader = scenario.leader
    start, target = np.array(leader.start_m, float), np.array(leader.target_m, float)
    direction = (target - start) / np.linalg.norm(target - start)
    arrival_direction = direction
    if leader.target_direction == "level" and np.hypot(direction[0], direction[1]) > 1e-9:
        arrival_direction = np.array([direction[0], direction[1], 0.0]) / np.hypot(direction[0], direction[1])
    return plan_leader(start, leader.start_speed_mps * direction, target, leader.target_speed_mps * arrival_direction,
                       max_accel_mps2=leader.max_accel_mps2, arrival_s=leader.arrival_s)


def _yaw(scenario, formation_name, v_leader, previous_yaw):
    config = scenario.formations[formation_name]
    if config.frame == "world":
        return math.radians(config.yaw_deg)
    return heading_yaw(v_leader, previous_yaw)


def _initial_state(scenario, plan, rng):
    n = scenario.swarm.n_drones
    p_leader, v_leader, _ = plan.state(0.0)
    position, velocity = np.empty((n, 3)), np.empty((n, 3))
    position[0], velocity[0] = p_leader, v_leader
    if scenario.swarm.initial == "cloud":
        position[1:] = p_leader + scenario.swarm.initial_spread_m * rng.standard_normal((n - 1, 3))
    else:
        formation = make_formation(scenario.formations[scenario.formation], n - 1, scenario.formation)
        yaw = _yaw(scenario, scenario.formation, v_leader, 0.0)
        slots = slot_positions(formation, p_leader, v_leader, 0.0, yaw)
        position[1:] = slots[: n - 1] + scenario.swarm.initial_spread_m * rng.standard_normal((n - 1, 3))
    velocity[1:] = v_leader
    return position, velocity


class _Run:
    """The mutable state of one simulation; ``control`` and ``advance`` are its two steps."""

    def __init__(self, scenario: Scenario):
        self.s = s = scenario
        self.plan = plan_for(s)
        self.n = n = s.swarm.n_drones
        self.rng = np.random.default_rng(s.seed)
        fault_streams = np.random.SeedSequence([s.seed, 1]).spawn(3)
        self.link_rng, self.wind_rng, self.loss_rng = (np.random.default_rng(q) for q in fault_streams)
        self.vehicle = VehicleParams(s.vehicle.mass_kg, s.vehicle.max_accel_mps2, s.vehicle.max_speed_mps)
        self.gains = BrakingGains(s.control.position_gain_per_s, s.control.velocity_gain_per_s, s.control.braking_fraction)
        self.names = list(s.formations)
        self._formations = {}
        self.n_slots = 0  # slots of the active formation; indices from here on are parking places for spares
        position, velocity = _initial_state(s, self.plan, self.rng)
        self.state = SwarmState(0.0, position, velocity)
        p0, v0, a0 = self.plan.state(0.0)
        self.link = LeaderLink(s.link.delay_s, s.link.loss_probability, self.link_rng, p0, v0, a0)
        self.wind = Wind(s.wind.constant_mps2, s.wind.gust_mps2, s.wind.gust_time_s, n, self.wind_rng)
        self.alive = np.ones(n, dtype=bool)
        self.leader, self.leader_kinematic, self.lost_leader_at = 0, True, None
        self.assigner = Assigner(s.assignment, n)
        self.monitor = SafetyMonitor(n, SafetyLimits(s.safety_distance_m, s.safety.max_speed_mps, s.safety.max_accel_mps2,
                                                      s.safety.min_altitude_m, s.safety.max_altitude_m))
        self.accel = np.zeros((n, 3))
        rotors = QuadrotorParams(s.vehicle.thrust_coefficient, s.vehicle.drag_coefficient, s.vehicle.arm_length_m,
                                 s.vehicle.max_rotor_speed_radps)
        self.actuators = ActuatorLog(n, s.vehicle.mass_kg, rotors)
        self.slot_now = np.full((n, 3), np.nan)
        self.phases, self.faults, self.transitions = [], [], []
        self.phase_key, self.yaw, self.transition, self.transition_key = None, 0.0, None, None
        self.guarded = False  # reactive layer on until a transition that failed CAPT's precondition settles
        self.pending_losses = sorted(s.faults.losses, key=lambda e: e.at_s)
        self.events = sorted(s.events, key=lambda e: e.at_s)

    def formation(self, name, count, n_followers):
        """The formation for ``count`` slots, with parking places for spares when it has fewer
        slots than ``n_followers``: indices from ``self.n_slots`` on are parking places."""
        cache_key = (name, count, n_followers)
        if cache_key not in self._formations:
            formation = make_formation(self.s.formations[name], count, name)
            n_slots = formation.offsets.shape[0]
            if n_followers > n_slots:
                parking = parking_offsets(formation.offsets, n_followers - n_slots,
                                          PARKING_SPACING * math.sqrt(2) * self.s.safety_distance_m)
                formation = custom_formation(np.vstack([formation.offsets, parking]), name=name)
            self._formations[cache_key] = (formation, n_slots)
        formation, self.n_slots = self._formations[cache_key]
        return formation

    def slots_held(self) -> np.ndarray:
        """(N,) each drone's slot of the formation, -1 for the leader, lost drones and spares."""
        slot_of = self.assigner.slot_of
        return np.where(slot_of < self.n_slots, slot_of, -1)

    def followers(self) -> np.ndarray:
        mask = self.alive.copy()
        if self.leader >= 0:
            mask[self.leader] = False
        return np.nonzero(mask)[0]

    def leader_truth(self, t):
        """True leader position, velocity, acceleration; the plan while drone 0 leads."""
        if self.leader < 0:
            return None
        if self.leader_kinematic:
            return self.plan.state(t)
        i = self.leader
        return self.state.position[i], self.state.velocity[i], self.accel[i]

    def apply_faults(self, t):
        lost = []
        while self.pending_losses and self.pending_losses[0].at_s <= t + 1e-9:
            lost += [i for i in self.pending_losses.pop(0).lose if self.alive[i]]
        lost += random_losses(self.s.faults.loss_rate_per_s, self.s.control_period_s,
                              np.nonzero(self.alive)[0], self.loss_rng).tolist()
        lost = sorted(set(lost))
        if lost:
            self.alive[lost] = False
            leader_lost = self.leader in lost
            self.faults.append({"at_s": t, "lost": lost, "leader_lost": bool(leader_lost), "new_leader": None})
            if leader_lost:
                self.lost_leader_at = (t, self.state.position[self.leader].copy())
                self.leader, self.leader_kinematic = -1, False
        if self.leader < 0 and self.lost_leader_at is not None:
            since, last_position = self.lost_leader_at
            followers = self.followers()
            if t >= since + self.s.faults.failover_delay_s - 1e-9 and followers.size:
                self.leader = promote_follower(self.state.position, followers, last_position)
                self.lost_leader_at = None
                self.faults.append({"at_s": t, "lost": [], "leader_lost": False, "new_leader": self.leader,
                                    "time_without_leader_s": t - since})

    def control(self, t):
        s = self.s
        self.apply_faults(t)
        truth = self.leader_truth(t)
        if truth is not None:
            self.link.send(t, *truth)
        p_leader, v_leader, a_leader, _ = self.link.estimate(t)
        followers = self.followers()
        name = s.formation
        for event in self.events:
            if event.at_s <= t + 1e-9:
                name = event.formation
        key = (name, self.leader, tuple(followers.tolist()))
        if key != self.phase_key:
            self.phases.append((name, t))
        self.phase_key = key
        keep_slots = s.faults.on_loss == "priority"
        formation = self.formation(name, s.n_followers if keep_slots else followers.size, followers.size)
        self.yaw = _yaw(s, name, v_leader, self.yaw)
        measured = self.state.position[followers]
        if s.link.position_noise_m > 0:
            measured = measured + s.link.position_noise_m * self.link_rng.standard_normal(measured.shape)
        velocity = self.state.velocity[followers]
        rotation = yaw_rotation(self.yaw)
        # safe mode plans a transition for every new problem: a formation change, and a loss or a
        # failover (so a spare flies into the hole, or the survivors close up, inside the proof)
        if s.assignment.transition == "safe" and key != self.transition_key:
            self.transition_key = key
            offsets = (measured - p_leader) @ rotation
            room = s.vehicle.max_speed_mps - float(np.linalg.norm(v_leader))
            self.transition = plan_safe_transition(t, offsets, formation.offsets, s.safety_distance_m,
                                                   s.vehicle.max_accel_mps2, room)
            self.transitions.append(self.transition.report())
            self.assigner.adopt(t, key, followers, self.transition.slot_of)
            self.guarded = not self.transition.precondition_holds
        self.accel[:] = 0.0
        self.slot_now[:] = np.nan
        if self.transition is not None and not self.transition.done(t):
            reference, d_reference, dd_reference = self.transition.reference(t)
            goal = p_leader + reference @ rotation.T
            self.slot_now[followers] = p_leader + self.transition.goal_offsets @ rotation.T
            self.accel[followers] = braking_law(measured, velocity, goal, v_leader + d_reference @ rotation.T,
                                                a_leader + dd_reference @ rotation.T, self.vehicle, self.gains, check=False)
        else:
            self.transition = None
            self.follower_control(t, key, followers, formation, measured, velocity, p_leader, v_leader, a_leader)
        if self.leader >= 0 and not self.leader_kinematic:  # a promoted leader flies the plan
            reference = self.plan.state(t)
            i = [self.leader]
            self.accel[i] = braking_law(self.state.position[i], self.state.velocity[i], reference[0][None],
                                        reference[1], reference[2], self.vehicle, self.gains, check=False)
        if self.guarded and self.transition is None:
            error = np.linalg.norm(self.slot_now[followers] - self.state.position[followers], axis=1)
            self.guarded = not bool(np.nanmax(error, initial=0.0) <= s.tolerance_m)
        if s.safety.reactive or self.guarded:
            flying = np.nonzero(self.alive)[0]
            movable = ~((flying == self.leader) & self.leader_kinematic)  # the plan's leader is an obstacle
            if flying.size > 1:
                self.accel[flying] = reactive_separation(self.state.position[flying], self.state.velocity[flying],
                                                         self.accel[flying], s.safety_distance_m,
                                                         s.vehicle.max_accel_mps2, movable, s.control_period_s)

    def follower_control(self, t, key, followers, formation, measured, velocity, p_leader, v_leader, a_leader):
        s = self.s
        lookahead = s.assignment.lookahead_s
        targets = slot_positions(formation, p_leader, v_leader, lookahead, self.yaw)
        slot_of = self.assigner.update(t, key, followers, measured, targets)
        has_slot = slot_of >= 0
        slots_here = slot_positions(formation, p_leader, v_leader, 0.0, self.yaw)
        slot_now = np.where(has_slot[:, None], slots_here[np.maximum(slot_of, 0)], np.nan)
        self.slot_now[followers] = slot_now
        if s.control.law == "paper":
            goal = np.where(has_slot[:, None], targets[np.maximum(slot_of, 0)], measured + v_leader * lookahead)
            self.accel[followers] = paper_law(measured, velocity, goal, lookahead, self.vehicle, check=False)
        else:
            goal = np.where(has_slot[:, None], slot_now, measured)
            self.accel[followers] = braking_law(measured, velocity, goal, v_leader, a_leader, self.vehicle, self.gains, check=False)

    def net_accel(self, dt):
        """Commanded acceleration plus wind for flying drones; free fall for lost ones."""
        accel = self.accel
        if self.wind.active:
            accel = accel + self.wind.step(dt)
        if not self.alive.all():
            accel = accel.copy()
            accel[~self.alive] = [0.0, 0.0, -GRAVITY_MPS2]
        return accel


def simulate(scenario: Scenario, *, progress=None) -> SimResult:
    """Run ``scenario`` and return its histories.

    Parameters
    ----------
    scenario : Scenario
    progress : callable(done_s, total_s), optional
        Called about 200 times during the run (for a progress bar).

    Raises
    ------
    SimulationError
        The state turned non-finite, or the run was interrupted (Ctrl-C); ``error.partial`` is a
        ``SimResult`` with ``completed=False`` holding everything up to that moment.
    """
    wall_start = time.perf_counter()
    assign(np.zeros((2, 3)), np.eye(3)[:2])  # load the compiled solver so solve times exclude it
    run = _Run(scenario)
    s = scenario
    dt = s.dt_s
    n_steps = int(round(s.duration_s / dt))
    control_every = max(1, int(round(s.control_period_s / dt)))
    record_every = max(1, int(round(s.record_period_s / dt)))
    history = History(n_steps // record_every + 1, run.n)
    path_length = np.zeros(run.n)
    previous_position = None
    report_every = max(1, n_steps // 200)
    error = None
    try:
        for k in range(n_steps + 1):
            t = k * dt
            if run.leader_kinematic:
                p_leader, v_leader, a_leader = run.plan.state(t)
                run.state.position[0], run.state.velocity[0] = p_leader, v_leader
            _check_finite(run.state.position, run.state.velocity, t)  # every step, before any solve sees it
            if k % control_every == 0:
                run.control(t)
                if run.leader_kinematic:
                    run.accel[0] = a_leader
                run.actuators.update(t, run.accel, run.yaw, run.alive)
            position, velocity = run.state.position, run.state.velocity
            run.monitor.update(t, position, velocity, run.accel, None if run.alive.all() else run.alive)
            if previous_position is not None:
                path_length += np.linalg.norm(position - previous_position, axis=1)
            previous_position = position.copy()
            if k % record_every == 0:
                history.record(t, position, velocity, run.accel,
                               thrust_vector(run.accel, run.vehicle.mass_kg, s.vehicle.gravity_compensation),
                               run.slots_held(), run.slot_now, run.alive, run.leader,
                               run.names.index(run.phase_key[0]), run.actuators.rotor_speed_max)
            if progress is not None and k % report_every == 0:
                progress(t, s.duration_s)
            if k == n_steps:
                break
            run.state = step(run.state, run.net_accel(dt), dt, run.vehicle.max_speed_mps, check=False)
    except KeyboardInterrupt:
        error = SimulationError(f"interrupted at t = {t:.2f} s", interrupted=True)
    except SimulationError as failure:
        error = failure
    result = _result(run, history, path_length, wall_start, error)
    if error is not None:
        error.partial = result
        raise error
    return result


def _check_finite(position, velocity, t):
    """Raise :class:`SimulationError` naming the first drone (its swarm index) with a non-finite state."""
    finite = np.isfinite(position).all(axis=1) & np.isfinite(velocity).all(axis=1)
    if not finite.all():
        raise SimulationError(f"state of drone {int(np.argmin(finite))} became non-finite at t = {t:.3f} s")


def _result(run, history, path_length, wall_start, error):
    arrays, slot_of, alive, times, leader_id, formation, rotor_speed_max = history.trimmed()
    return SimResult(
        scenario=run.s, leader_plan=run.plan, time=times, position=arrays["position"], velocity=arrays["velocity"],
        accel=arrays["accel"], thrust=arrays["thrust"], slot_of=slot_of, slot_position=arrays["slot_position"],
        leader_id=leader_id, alive=alive, formation_index=formation, formation_names=run.names, phases=run.phases,
        faults=run.faults, transitions=run.transitions, slot_changes=run.assigner.changes_array(),
        assignment_solve_s=np.array(run.assigner.solve_seconds), safety=run.monitor.report(),
        close_pairs=run.monitor.close_pairs(), path_length_m=path_length,
        rotor_speed_max=rotor_speed_max, actuators=run.actuators.report(),
        wall_time_s=time.perf_counter() - wall_start, completed=error is None,
        stop_reason=None if error is None else str(error),
    )
