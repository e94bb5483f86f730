"""``simulate(scenario) -> SimResult``: the only loop over time.

Per integration step ``dt_s``: the leader's state comes from its plan; every control period
``control_period_s`` (a multiple of ``dt_s``) faults are applied, the followers' estimate of the
leader is updated over the link, the slot targets ``p_L + v_L·Δt + R·d_j`` are computed,
followers are (re)assigned with Kuhn–Munkres, and the control law gives accelerations that are
held until the next control step (zero-order hold) and run through the actuator chain (thrust,
attitude, X-quadrotor rotor speeds, :class:`~swarmshape.sim.actuators.ActuatorLog`); the point masses
are integrated exactly for that constant acceleration plus any wind. Drone 0 starts as the leader.

Spares: when a formation has fewer slots than there are followers (a CSV), parking places
``1.1 · 2√2 R`` apart above the formation (:func:`~swarmshape.safety.capt.parking_offsets`) are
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

from swarmshape.sim.actuators import GRAVITY_MPS2, ActuatorLog, QuadrotorParams, thrust_vector
from swarmshape.assignment import assign
from swarmshape.sim.matching_policy import Assigner
from swarmshape.sim.control import BrakingGains, VehicleParams
from swarmshape.sim.dynamics import SwarmState, step
from swarmshape.sim import stages
from swarmshape.sim.faults import LeaderLink, Wind
from swarmshape.model.formations import custom_formation, slot_positions
from swarmshape.model.leader import LeaderPlan, plan_leader
from swarmshape.sim.recorder import MemoryRecorder
from swarmshape.sim.results import SimResult, SimulationError
from swarmshape.safety.monitor import SafetyLimits, SafetyMonitor
from swarmshape.model.scenario import Scenario, make_formation
from swarmshape.safety.capt import PARKING_SPACING, parking_offsets

__all__ = ["SimResult", "SimulationError", "simulate", "plan_for"]


def plan_for(scenario: Scenario) -> LeaderPlan:
    """The leader's plan: the start velocity points along start -> target; the target velocity too,
    or horizontally with the same heading (``target_direction = "level"``). A leader whose start is
    its target (both speeds 0) hovers there."""
    leader = scenario.leader
    start, target = np.array(leader.start_m, float), np.array(leader.target_m, float)
    distance = np.linalg.norm(target - start)
    direction = (target - start) / distance if distance > 0 else np.zeros(3)  # a hovering leader
    arrival_direction = direction
    if leader.target_direction == "level" and np.hypot(direction[0], direction[1]) > 1e-9:
        arrival_direction = np.array([direction[0], direction[1], 0.0]) / np.hypot(direction[0], direction[1])
    return plan_leader(start, leader.start_speed_mps * direction, target, leader.target_speed_mps * arrival_direction,
                       max_accel_mps2=leader.max_accel_mps2, arrival_s=leader.arrival_s)


def _initial_state(scenario, plan, rng):
    n = scenario.swarm.n_drones
    p_leader, v_leader, _ = plan.state(0.0)
    position, velocity = np.empty((n, 3)), np.empty((n, 3))
    position[0], velocity[0] = p_leader, v_leader
    if scenario.swarm.initial == "cloud":
        position[1:] = p_leader + scenario.swarm.initial_spread_m * rng.standard_normal((n - 1, 3))
    else:
        formation = make_formation(scenario.formations[scenario.formation], n - 1, scenario.formation)
        yaw = stages.formation_yaw(scenario, scenario.formation, v_leader, 0.0)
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

    def control(self, t):
        """One control step: the stages of :mod:`swarmshape.sim.stages`, in order."""
        stages.apply_faults(self, t)
        sensed = stages.sense(self, t)
        targets = stages.choose_formation(self, t, sensed)
        self.yaw = targets.yaw
        stages.plan_transition(self, t, sensed, targets)
        ref = stages.reference(self, t, sensed, targets)
        self.slot_now[:] = np.nan
        self.slot_now[sensed.followers] = ref.slot_now
        accel = stages.control_law(self, t, sensed, ref)
        self.accel = stages.safety_filter(self, sensed, accel)

    def net_accel(self, dt):
        """Commanded acceleration plus wind for flying drones; free fall for lost ones."""
        accel = self.accel
        if self.wind.active:
            accel = accel + self.wind.step(dt)
        if not self.alive.all():
            accel = accel.copy()
            accel[~self.alive] = [0.0, 0.0, -GRAVITY_MPS2]
        return accel


def simulate(scenario: Scenario, *, progress=None, recorder=None) -> SimResult:
    """Run ``scenario`` and return its histories.

    Parameters
    ----------
    scenario : Scenario
    progress : callable(done_s, total_s), optional
        Called about 200 times during the run (for a progress bar).
    recorder : callable(n_frames, n_drones) -> recorder, optional
        Where the histories go: default in memory (float64,
        :class:`~swarmshape.sim.recorder.MemoryRecorder`); for large runs
        ``lambda frames, drones: StreamRecorder(path, frames, drones)`` streams float32 frames to
        an HDF5 file and the result's arrays are read from it (:mod:`swarmshape.sim.recorder`).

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
    history = (recorder or MemoryRecorder)(n_steps // record_every + 1, run.n)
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
                run.monitor.end_interval(t, run.state.position, run.state.velocity)  # separation, continuously
                run.control(t)
                if run.leader_kinematic:
                    run.accel[0] = a_leader
                run.actuators.update(t, run.accel, run.yaw, run.alive)
            position, velocity = run.state.position, run.state.velocity
            run.monitor.update(t, position, velocity, run.accel, None if run.alive.all() else run.alive)
            if previous_position is not None:
                path_length += np.linalg.norm(position - previous_position, axis=1)
            previous_position = position
            if k % record_every == 0:
                history.record(t, position=position, velocity=velocity, accel=run.accel,
                               thrust=thrust_vector(run.accel, run.vehicle.mass_kg, s.vehicle.gravity_compensation),
                               slot_of=run.slots_held(), slot_position=run.slot_now, alive=run.alive,
                               leader_id=run.leader, formation_index=run.names.index(run.phase_key[0]),
                               rotor_speed_max=run.actuators.rotor_speed_max)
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
    safety, close_pairs = run.monitor.report(), run.monitor.close_pairs()
    slot_changes = run.assigner.changes_array()
    arrays = history.finish({"scenario": run.s.name, "formation_names": run.names},
                            {"slot_changes": slot_changes, "close_pairs": close_pairs, "path_length_m": path_length})
    return SimResult(
        scenario=run.s, leader_plan=run.plan, time=np.asarray(arrays["time"]), position=arrays["position"],
        velocity=arrays["velocity"], accel=arrays["accel"], thrust=arrays["thrust"], slot_of=arrays["slot_of"],
        slot_position=arrays["slot_position"], slot_distance=arrays["slot_distance"],
        leader_id=np.asarray(arrays["leader_id"]), alive=arrays["alive"],
        formation_index=np.asarray(arrays["formation_index"]), formation_names=run.names, phases=run.phases,
        faults=run.faults, transitions=run.transitions, slot_changes=slot_changes,
        assignment_solve_s=np.array(run.assigner.solve_seconds), safety=safety,
        close_pairs=close_pairs, path_length_m=path_length,
        rotor_speed_max=arrays["rotor_speed_max"], actuators=run.actuators.report(),
        wall_time_s=time.perf_counter() - wall_start, completed=error is None,
        stop_reason=None if error is None else str(error),
        recording=str(history.path) if hasattr(history, "path") else None,
    )
