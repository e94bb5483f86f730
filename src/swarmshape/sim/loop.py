"""``simulate(scenario) -> SimResult``: the only loop over time, and the only writer of the run state.

Per integration step ``dt_s``: the leader's state comes from its plan; every control period
``control_period_s`` (a multiple of ``dt_s``) the stages of :mod:`swarmshape.sim.stages` run in
order — faults, the leader's state over the link, sensing, the formation and its slots
``p_L + v_L·Δt + R·d_j``, a safe transition's plan, Kuhn–Munkres matching
(:class:`~swarmshape.sim.matching_policy.MatchingPolicy`), the reference, the control law and the
safety filter — and the accelerations are held until the next control step (zero-order hold) and
run through the actuator chain (thrust, attitude, X-quadrotor rotor speeds,
:class:`~swarmshape.sim.actuators.ActuatorLog`); the point masses are integrated exactly for that
constant acceleration plus any wind. What is integrated is what the vehicle can fly: the command
projected into the thrust cone (:class:`~swarmshape.sim.dynamics.ThrustCone`, unless
``dynamics.thrust_cone = false``); both are recorded (``accel``, ``accel_achieved``). Drone 0
starts as the leader; while it flies the plan exactly it is outside the cone.

Spares: a formation with fewer slots than followers gets parking places (:class:`~.setup.Setup`);
recorded ``slot_of`` is -1 for a spare, and its ``slot_position`` is its parking place.

Failover rule: when the leader is lost, the followers fly on the last leader state they heard for
``faults.failover_delay_s``; then the alive follower closest to the lost leader's last position is
promoted. It takes over the leader's guidance by tracking the leader's planned trajectory with the
follower control law, and the formation is re-generated for one drone fewer around it.
"""

from __future__ import annotations

import signal
import threading
import time

import numpy as np

from swarmshape.assignment import assign
from swarmshape.model import Scenario, ScenarioError
from swarmshape.safety import FilterLog, SafetyMonitor, StallWatch
from swarmshape.sim import stages
from swarmshape.sim.actuators import ActuatorLog, thrust_vector
from swarmshape.sim.dynamics import Achieved, SwarmState, achieved_acceleration, step
from swarmshape.sim.faults import LeaderLink, Wind, fall, ground_height
from swarmshape.sim.matching_policy import MatchingPolicy
from swarmshape.sim.recorder import choose_recorder
from swarmshape.sim.results import SimResult, SimulationError
from swarmshape.sim.setup import Setup, control_steps, initial_state, plan_for

__all__ = ["SimResult", "SimulationError", "simulate", "plan_for"]


class _RunState:
    """Everything a run changes as it goes; only :func:`simulate` and :func:`_control_step` write it."""

    def __init__(self, setup: Setup):
        s = setup.scenario
        n = s.swarm.n_drones
        rng = np.random.default_rng(s.seed)
        link_rng, wind_rng, self.loss_rng = (np.random.default_rng(q) for q in np.random.SeedSequence([s.seed, 1]).spawn(3))
        self.link_rng = link_rng
        self.state = SwarmState(0.0, *initial_state(s, setup.plan, rng))
        self.quadrotors = None  # the rigid bodies' state when dynamics.model = "quadrotor"
        self.measured_rotors = None  # (rotor speeds (N, 4) rad/s, tilt (N,) rad) the quadrotors last flew with
        if setup.quadrotor is not None:
            hover = setup.quadrotor.hover_state(self.state.position)
            hover.velocity[:] = self.state.velocity
            self.quadrotors = hover
            self.measured_rotors = (hover.rotor_speeds.copy(), np.zeros(n))
        self.link = LeaderLink(s.link.delay_s, s.link.loss_probability, link_rng, *setup.plan.state(0.0))
        self.wind = Wind(s.wind.constant_mps2, s.wind.gust_mps2, s.wind.gust_time_s, n, wind_rng)
        self.fleet = stages.Fleet(np.ones(n, dtype=bool))
        self.losses_done = 0
        self.matching = MatchingPolicy(s.assignment, n)
        self.ground_z_m = ground_height(s)  # lost drones fall to it and rest there
        self.resting = None  # (N,) m: the height each lost drone rests at after the step being flown (NaN: falls)
        self.monitor = SafetyMonitor(n, setup.limits, self.ground_z_m)
        self.actuators = ActuatorLog(n, s.vehicle.mass_kg, setup.rotors)
        self.accel = np.zeros((n, 3))  # commanded, m/s², world
        self.achieved = Achieved(self.accel, np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))  # what flies
        self.slot_now = np.full((n, 3), np.nan)
        self.n_slots = 0  # slots of the active formation; indices from here on are parking places for spares
        self.phases, self.faults, self.transitions = [], [], []
        self.phase_key, self.yaw, self.transition, self.transition_key = None, 0.0, None, None
        self.guarded = False  # reactive layer on until a transition that failed CAPT's precondition settles
        self.filter_log = FilterLog(s.safety.filter, None if setup.barrier is None else setup.barrier.authority,
                                    setup.leader_accel_mps2, setup.control_period_s)
        self.stalls = StallWatch(n, s.safety.stall_s, s.tolerance_m)

    def slots_held(self) -> np.ndarray:
        """(N,) each drone's slot of the formation, -1 for the leader, lost drones and spares."""
        slot_of = self.matching.slot_of
        return np.where(slot_of < self.n_slots, slot_of, -1)

    def net_accel(self, dt: float) -> np.ndarray:
        """The acceleration flown plus wind for flying drones; for lost ones the fall to the ground
        (:func:`~swarmshape.sim.faults.fall`; :meth:`land` rests them there after the step), m/s², world."""
        accel = self.achieved.accel
        if self.wind.active:
            accel = accel + self.wind.step(dt)
        self.resting = None
        if not self.fleet.alive.all():
            accel = accel.copy()
            lost = ~self.fleet.alive
            accel[lost], self.resting = self.falling(lost, dt)
        return accel

    def falling(self, lost: np.ndarray, dt: float):
        """``(accel (L, 3), rest_z (N,))`` of the ``lost`` drones over the next step (NaN: not at rest after it)."""
        accel, rest = fall(self.state.position[lost], self.state.velocity[lost], dt, self.ground_z_m)
        resting = np.full(lost.size, np.nan)
        resting[lost] = rest
        return accel, resting

    def land(self, state: SwarmState) -> SwarmState:
        """Lost drones that reached the ground in the step just flown rest on it: velocity 0, height
        the ground's exactly."""
        if self.resting is not None:
            down = ~np.isnan(self.resting)
            state.velocity[down] = 0.0
            state.position[down, 2] = self.resting[down]
        return state


def _control_step(setup: Setup, run: _RunState, t: float):
    """One control step: the stages in order; their outputs are stored here and nowhere else."""
    s, position, velocity = setup.scenario, run.state.position, run.state.velocity
    faults = stages.apply_faults(run.fleet, setup, run.losses_done, t, position, run.loss_rng)
    run.fleet, run.losses_done = faults.fleet, faults.losses_done
    run.faults.extend(faults.records)
    truth = stages.leader_truth(run.fleet, setup, t, position, velocity, run.achieved.accel)
    if truth is not None:
        run.link.send(t, *truth)
    sensed = stages.sense(run.link.estimate(t), run.fleet.followers(), position, velocity, s.link.position_noise_m,
                          run.link_rng)
    targets = stages.choose_formation(setup, t, sensed, run.fleet.leader, run.yaw)
    if targets.key != run.phase_key:
        run.phases.append((targets.name, t))
    run.phase_key, run.yaw, run.n_slots = targets.key, targets.yaw, targets.n_slots
    if s.assignment.transition == "safe" and targets.key != run.transition_key:
        run.transition_key = targets.key
        run.transition = stages.plan_transition(setup, t, sensed, targets)
        run.transitions.append({**run.transition.report(), "max_tracking_error_m": 0.0, "max_tracking_spread_m": 0.0})
        run.matching.adopt(t, targets.key, sensed.followers, run.transition.slot_of)
        run.guarded = not run.transition.precondition_holds
    if run.transition is not None and run.transition.done(t):
        run.transition = None
    if run.transition is not None:
        ref = stages.transition_reference(run.transition, t, sensed, targets)
        report = run.transitions[-1]  # how far the vehicles are from CAPT's reference (its proof assumes 0)
        error, spread = stages.tracking_error(ref, sensed)
        report["max_tracking_error_m"] = max(report["max_tracking_error_m"], error)
        report["max_tracking_spread_m"] = max(report["max_tracking_spread_m"], spread)
    else:
        ahead = stages.lookahead_slots(targets, sensed, s.assignment.lookahead_s)
        matched = stages.matched_positions(sensed, s.assignment.lookahead_s, s.assignment.compare)
        slot_of = run.matching.update(t, targets.key, sensed.followers, matched, ahead)
        ref = stages.slot_reference(targets, sensed, slot_of, ahead, s.assignment.lookahead_s, s.control.law == "paper")
    run.slot_now[:] = np.nan
    run.slot_now[sensed.followers] = ref.slot_now
    accel = stages.control_law(setup, t, run.fleet, sensed, ref, position, velocity)
    run.guarded = stages.still_guarded(run.guarded, run.transition is not None, run.slot_now, position,
                                       sensed.followers, s.tolerance_m)
    begin = time.perf_counter()
    proven = run.transition is not None and run.transition.precondition_holds
    turn = s.safety.stall_turn_deg
    if setup.barrier is not None and not proven and turn > 0 and run.stalls.stalled.any():  # stalled drones turn aside
        slot_accel = np.zeros_like(velocity)
        slot_accel[sensed.followers] = ref.goal_accel
        accel = run.stalls.break_ties(accel, run.slot_now, slot_accel, turn)
    run.accel, step = stages.safety_filter(setup, t, run.fleet, run.guarded, accel, position, velocity, proven)
    if proven and setup.barrier is not None:
        run.filter_log.proven_steps += 1
    if step is not None:
        run.filter_log.add(t, step, time.perf_counter() - begin, first=t <= 0.0)
        run.stalls.update(t, np.linalg.norm(run.slot_now - position, axis=1), step.held)


def simulate(scenario: Scenario, *, progress=None, recorder=None, record: str = "auto",
             recording_path=None) -> SimResult:
    """Run ``scenario`` and return its histories.

    Parameters
    ----------
    scenario : Scenario
    progress : callable(done_s, total_s), optional
        Called about 200 times during the run (for a progress bar).
    recorder : callable(n_frames, n_drones) -> recorder, optional
        Where the histories go; overrides ``record``. E.g. ``lambda frames, drones:
        StreamRecorder(path, frames, drones)`` (:mod:`swarmshape.sim.recorder`).
    record : {"auto", "memory", "stream"}
        In memory (float64) or streamed (float32 frames to the HDF5 file ``recording_path``, the
        result's arrays read from it). ``"auto"`` streams when ``recording_path`` is given and the
        run is large (:func:`~swarmshape.sim.recorder.streams_by_default`: from 2,000 drones or a
        history above 256 MB), else keeps it in memory.
    recording_path : path, optional
        The HDF5 file for a streamed run (``RUN_DIR/trajectories.h5`` from ``swarmshape run``).

    Raises
    ------
    SimulationError
        The run stopped early: the state turned non-finite, it was interrupted (Ctrl-C;
        ``error.interrupted``), any other error was raised mid-run (a solver's ``RuntimeError`` or
        ``ValueError``, ``OSError`` from a full disk; the error is ``__cause__``), or the recording
        could not be written whole. ``error.partial`` is a ``SimResult`` with ``completed=False``
        and ``stop_reason`` saying why, holding everything up to that moment; its recording is
        consistent (every per-frame array has the same length). A second Ctrl-C while the recording
        is finished is ignored.
    ValueError
        ``record`` is not one of the three, or ``"stream"`` without a ``recording_path``
        (:class:`~swarmshape.model.ScenarioError` for a scenario file met when first used, e.g. a
        formation's CSV: the recording is closed whole first).
    """
    make_recorder = choose_recorder(scenario, record, recording_path)  # checks record and its path
    make_recorder = recorder or make_recorder
    wall_start = time.perf_counter()
    assign(np.zeros((2, 3)), np.eye(3)[:2])  # load the compiled solver so solve times exclude it
    setup = Setup.from_scenario(scenario)
    run = _RunState(setup)
    s = scenario
    dt = s.dt_s
    n_steps = int(round(s.duration_s / dt))
    control_every = control_steps(s)
    record_every = max(1, int(round(s.record_period_s / dt)))
    path_length = np.zeros(s.swarm.n_drones)
    previous_position = None
    report_every = max(1, n_steps // 200)
    error, t = None, 0.0
    with _Interrupts() as interrupts:  # Ctrl-C stops the loop once; the recording is always finished whole
        history = make_recorder(n_steps // record_every + 1, s.swarm.n_drones)
        try:
            interrupts.arm()
            for k in range(n_steps + 1):
                if interrupts.requested:  # its KeyboardInterrupt was swallowed somewhere: stop now
                    raise KeyboardInterrupt
                t = k * dt
                if run.fleet.leader_kinematic:
                    p_leader, v_leader, a_leader = setup.plan.state(t)
                    run.state.position[0], run.state.velocity[0] = p_leader, v_leader
                _check_finite(run.state.position, run.state.velocity, t)  # every step, before any solve sees it
                if k % control_every == 0:
                    run.monitor.end_interval(t, run.state.position, run.state.velocity)  # separation, continuously
                    _control_step(setup, run, t)
                    flown = run.fleet.alive.copy()
                    if run.fleet.leader_kinematic:
                        run.accel[0] = a_leader
                        flown[0] = False  # the plan's leader flies its plan exactly
                    if run.quadrotors is None:  # a quadrotor's achieved acceleration comes from flying it
                        run.achieved = achieved_acceleration(run.accel, setup.cone, flown)
                    run.actuators.update(t, run.accel, run.achieved, run.yaw, flown, run.measured_rotors)  # vehicles only
                position, velocity, alive = run.state.position, run.state.velocity, run.fleet.alive
                run.monitor.update(t, position, velocity, run.achieved.accel, None if alive.all() else alive)
                if previous_position is not None:
                    path_length += np.linalg.norm(position - previous_position, axis=1)
                previous_position = position
                if k % record_every == 0:
                    _record(history, setup, run, t)
                if progress is not None and k % report_every == 0:
                    progress(t, s.duration_s)
                if k == n_steps:
                    break
                if run.quadrotors is None:
                    run.state = run.land(step(run.state, run.net_accel(dt), dt, s.vehicle.max_speed_mps, check=False))
                else:
                    run.state = _fly_quadrotors(setup, run, dt)
        except KeyboardInterrupt:
            error = SimulationError(f"interrupted at t = {t:.2f} s", interrupted=True)
        except SimulationError as failure:
            error = failure
            if not np.isfinite(run.state.position).all():  # the monitor sees it: separation cannot be shown
                run.monitor.update(t, run.state.position, run.state.velocity, run.achieved.accel, run.fleet.alive)
        except ScenarioError:  # bad input met when first used (a formation's file): no run, but a whole file
            interrupts.disarm()
            history.finish()
            raise
        except Exception as failure:  # a solver's error, a full disk, ...: a failed run (bad input is caught before)
            error = SimulationError(f"failed at t = {t:.2f} s: {type(failure).__name__}: {failure}")
            error.__cause__ = failure
        interrupts.disarm()
        if error is not None and getattr(history, "recorded", 1) == 0:  # stopped before the first frame: keep the start
            try:
                _record(history, setup, run, t)
            except OSError:
                pass
        try:
            result = _result(setup, run, history, path_length, wall_start, error)
        except Exception as failure:  # the run was simulated: never taken for bad input (exit 2)
            stopped = SimulationError(f"simulated to t = {t:.2f} s, but its results could not be built: "
                                      f"{type(failure).__name__}: {failure}")
            raise stopped from failure
    if result.stop_reason is not None:
        error = error or SimulationError(result.stop_reason)
        error.partial = result
        raise error
    return result


class _Interrupts:
    """SIGINT (Ctrl-C) during a run: held back while the recording is opened, then (:meth:`arm`)
    the first one raises ``KeyboardInterrupt`` and stops the loop; every later one, and any after
    :meth:`disarm`, is ignored until the context ends, so that finishing the recording (flushing
    the last frames, closing the file) cannot be cut short by a second Ctrl-C. Signals reach only
    the main thread; elsewhere (a sweep's worker) this does nothing."""

    def __init__(self):
        self.armed, self.held, self.previous = False, 0, None
        self.requested = False  # a Ctrl-C stopped the run; checked every step, since Python swallows an
        # exception raised while it runs a weakref callback or __del__ (the raise is then lost)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc):
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)
        return False

    def _handle(self, signum, frame):
        if self.armed:
            self.armed, self.requested = False, True
            raise KeyboardInterrupt
        self.held += 1

    def arm(self):
        """From now on the first Ctrl-C stops the run (one held back meanwhile does so at once)."""
        self.armed = True
        if self.held:
            self.held, self.armed = 0, False
            raise KeyboardInterrupt

    def disarm(self):
        self.armed = False


def _fly_quadrotors(setup: Setup, run: _RunState, dt: float) -> SwarmState:
    """Fly the rigid bodies ``dt`` s under the held commands (controller, mixer, RK4 at the inner
    rate), then wind as an acceleration on top and the fall to the ground for lost drones; stores what flew."""
    quadrotors = run.quadrotors
    quadrotors.position[:], quadrotors.velocity[:] = run.state.position, run.state.velocity  # the plan's leader
    flown, achieved = setup.quadrotor.step(quadrotors, run.accel, run.yaw, dt)
    position, velocity = flown.position, flown.velocity
    accel = achieved.accel
    if run.wind.active:
        gust = run.wind.step(dt)
        position += 0.5 * gust * dt * dt
        velocity += gust * dt
        accel = accel + gust
    if run.fleet.leader_kinematic:  # the plan's leader flies its plan exactly: its acceleration is the plan's
        accel = accel.copy()  # (the rigid body's response to it reached 100.8 m/s² in Experiment 1, review)
        accel[0] = setup.plan.state(run.state.t)[2]
    lost = ~run.fleet.alive
    run.resting = None
    if lost.any():
        drop, run.resting = run.falling(lost, dt)
        fell = step(SwarmState(run.state.t, run.state.position[lost], run.state.velocity[lost]), drop, dt, check=False)
        position[lost], velocity[lost] = fell.position, fell.velocity
        accel = accel.copy()
        accel[lost] = drop
    run.quadrotors = flown
    run.achieved = Achieved(accel, achieved.cut, achieved.saturated)
    run.measured_rotors = (achieved.rotor_speeds, achieved.tilt)
    return run.land(SwarmState(run.state.t + dt, position.copy(), velocity.copy()))


def _record(history, setup, run, t):
    """One frame of the histories: the state now, the commands held, each drone's slot."""
    s, state = setup.scenario, run.state
    formation = setup.names.index(run.phase_key[0]) if run.phase_key is not None else setup.names.index(s.formation)
    history.record(t, position=state.position, velocity=state.velocity, accel=run.accel,
                   accel_achieved=run.achieved.accel,
                   thrust=thrust_vector(run.achieved.accel, s.vehicle.mass_kg, s.vehicle.gravity_compensation),
                   slot_of=run.slots_held(), slot_position=run.slot_now, alive=run.fleet.alive,
                   leader_id=run.fleet.leader, formation_index=formation,
                   rotor_speed_max=run.actuators.rotor_speed_max)


def _filter_report(run) -> dict:
    """The safety filter's section of the summary, with its stalls when the barrier filter ran."""
    report = run.filter_log.report()
    if run.filter_log.authority is not None:
        report["stalls"] = run.stalls.report()
    return report


def _check_finite(position, velocity, t):
    """Raise :class:`SimulationError` naming the first drone (its swarm index) with a non-finite state."""
    finite = np.isfinite(position).all(axis=1) & np.isfinite(velocity).all(axis=1)
    if not finite.all():
        raise SimulationError(f"state of drone {int(np.argmin(finite))} became non-finite at t = {t:.3f} s")


def _result(setup, run, history, path_length, wall_start, error):
    """Finish the recording and build the result; ``stop_reason`` says why a run stopped early, and
    which frames the recording holds when a write failed (a full disk)."""
    safety, close_pairs = run.monitor.report(), run.monitor.close_pairs()
    slot_changes = run.matching.changes_array()
    arrays = history.finish({"scenario": setup.scenario.name, "formation_names": setup.names},
                            {"slot_changes": slot_changes, "close_pairs": close_pairs, "path_length_m": path_length})
    reason = None if error is None else str(error)
    failed = getattr(history, "write_error", None)
    if failed is not None:
        kept = np.asarray(arrays["time"])
        note = (f"the recording keeps the {kept.size} frames written whole (to t = "
                f"{kept[-1] if kept.size else 0.0:.2f} s) after {type(failed).__name__}: {failed}")
        reason = note if reason is None else f"{reason}; {note}"
    return SimResult(
        scenario=setup.scenario, leader_plan=setup.plan, time=np.asarray(arrays["time"]), position=arrays["position"],
        velocity=arrays["velocity"], accel=arrays["accel"], accel_achieved=arrays["accel_achieved"],
        thrust=arrays["thrust"], slot_of=arrays["slot_of"],
        slot_position=arrays["slot_position"], slot_distance=arrays["slot_distance"],
        leader_id=np.asarray(arrays["leader_id"]), alive=arrays["alive"],
        formation_index=np.asarray(arrays["formation_index"]), formation_names=setup.names, phases=run.phases,
        faults=run.faults, transitions=run.transitions, slot_changes=slot_changes,
        assignment_solve_s=np.array(run.matching.solve_seconds), safety=safety,
        close_pairs=close_pairs, path_length_m=path_length,
        rotor_speed_max=arrays["rotor_speed_max"], actuators=run.actuators.report(),
        safety_filter=_filter_report(run), safety_filter_ms=run.filter_log.timing(),
        wall_time_s=time.perf_counter() - wall_start, completed=reason is None, stop_reason=reason,
        recording=str(history.path) if hasattr(history, "path") else None,
    )
