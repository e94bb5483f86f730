"""The control step as a pipeline of stages, each a function with explicit inputs and outputs.

One control step of :func:`swarmshape.sim.loop.simulate` is::

    faults -> sense -> formation -> transition plan -> reference (transition or assigned slot)
           -> control law -> safety filter

then the loop integrates, checks separation over the interval and records. Faults come before
sensing because a lost leader sends nothing. Every stage works on ``(K, 3)`` arrays and costs at
most O(N log N) per step (k-d trees for neighbours; the assignment is the sparse certified solver
from 1,000 drones, warm-started). The stages read the run's state (:class:`~swarmshape.sim.loop._Run`)
and return their outputs as small frozen records; only the stages that own a piece of state
(faults: who flies and leads; the assigner: who holds which slot; the transition plan) change it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmshape.sim.control import braking_law, paper_law
from swarmshape.sim.faults import promote_follower, random_losses
from swarmshape.model.formations import heading_yaw, slot_positions, yaw_rotation
from swarmshape.safety.reactive import reactive_separation
from swarmshape.safety.capt import plan_safe_transition

__all__ = ["formation_yaw", "Sensed", "Targets", "Reference", "apply_faults", "sense", "choose_formation", "plan_transition",
           "reference", "control_law", "safety_filter"]


@dataclass(frozen=True, eq=False)
class Sensed:
    """What the followers know at ``t``: the leader over the link (m, m/s, m/s², world), their
    own measured positions (with noise) and velocities, (K, 3), for the followers' swarm ids."""

    p_leader: np.ndarray
    v_leader: np.ndarray
    a_leader: np.ndarray
    followers: np.ndarray
    measured: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True, eq=False)
class Targets:
    """The active formation: its name, the problem key (formation, leader, followers), the
    formation (slots and parking places), the yaw of its frame (rad) and that rotation (3, 3)."""

    name: str
    key: tuple
    formation: object
    yaw: float
    rotation: np.ndarray


@dataclass(frozen=True, eq=False)
class Reference:
    """Where each follower should be: goal position, velocity, acceleration (K, 3), world;
    ``slot_now`` (K, 3) the slot it flies to now (NaN: none); ``paper_goal`` the paper law's
    look-ahead goal (None unless that law follows slots)."""

    goal: np.ndarray
    goal_velocity: np.ndarray
    goal_accel: np.ndarray
    slot_now: np.ndarray
    paper_goal: np.ndarray | None = None


def formation_yaw(scenario, formation_name, v_leader, previous_yaw) -> float:
    """Yaw (rad) of a formation's frame: fixed in the world frame, else the leader's heading."""
    config = scenario.formations[formation_name]
    if config.frame == "world":
        return math.radians(config.yaw_deg)
    return heading_yaw(v_leader, previous_yaw)


def apply_faults(run, t):
    """Faults stage: scheduled and random losses, a lost leader, and promotion after the delay.
    Changes ``run.alive``, ``run.leader``, ``run.faults``."""
    lost = []
    while run.pending_losses and run.pending_losses[0].at_s <= t + 1e-9:
        lost += [i for i in run.pending_losses.pop(0).lose if run.alive[i]]
    lost += random_losses(run.s.faults.loss_rate_per_s, run.s.control_period_s,
                          np.nonzero(run.alive)[0], run.loss_rng).tolist()
    lost = sorted(set(lost))
    if lost:
        run.alive[lost] = False
        leader_lost = run.leader in lost
        run.faults.append({"at_s": t, "lost": lost, "leader_lost": bool(leader_lost), "new_leader": None})
        if leader_lost:
            run.lost_leader_at = (t, run.state.position[run.leader].copy())
            run.leader, run.leader_kinematic = -1, False
    if run.leader < 0 and run.lost_leader_at is not None:
        since, last_position = run.lost_leader_at
        followers = run.followers()
        if t >= since + run.s.faults.failover_delay_s - 1e-9 and followers.size:
            run.leader = promote_follower(run.state.position, followers, last_position)
            run.lost_leader_at = None
            run.faults.append({"at_s": t, "lost": [], "leader_lost": False, "new_leader": run.leader,
                               "time_without_leader_s": t - since})


def sense(run, t) -> Sensed:
    """Sense stage: the leader's true state goes over the link; followers read their estimate
    and measure themselves (position noise from the link's generator)."""
    truth = run.leader_truth(t)
    if truth is not None:
        run.link.send(t, *truth)
    p_leader, v_leader, a_leader, _ = run.link.estimate(t)
    followers = run.followers()
    return Sensed(p_leader, v_leader, a_leader, followers, *_measure(run, followers))


def _measure(run, followers):
    measured = run.state.position[followers]
    noise = run.s.link.position_noise_m
    if noise > 0:
        measured = measured + noise * run.link_rng.standard_normal(measured.shape)
    return measured, run.state.velocity[followers]


def choose_formation(run, t, sensed: Sensed) -> Targets:
    """Formation stage: the formation of the latest event, sized for the followers (parking
    places for spares), and the yaw of its frame. A new key starts a phase."""
    s = run.s
    name = s.formation
    for event in run.events:
        if event.at_s <= t + 1e-9:
            name = event.formation
    key = (name, run.leader, tuple(sensed.followers.tolist()))
    if key != run.phase_key:
        run.phases.append((name, t))
    run.phase_key = key
    count = s.n_followers if s.faults.on_loss == "priority" else sensed.followers.size
    formation = run.formation(name, count, sensed.followers.size)
    yaw = formation_yaw(s, name, sensed.v_leader, run.yaw)
    return Targets(name, key, formation, yaw, yaw_rotation(yaw))


def plan_transition(run, t, sensed: Sensed, targets: Targets):
    """Transition stage (safe mode): every new problem — a formation change, a loss, a failover —
    gets a CAPT plan from the measured positions; its slots are adopted at once."""
    s = run.s
    if s.assignment.transition != "safe" or targets.key == run.transition_key:
        return
    run.transition_key = targets.key
    offsets = (sensed.measured - sensed.p_leader) @ targets.rotation
    room = s.vehicle.max_speed_mps - float(np.linalg.norm(sensed.v_leader))
    run.transition = plan_safe_transition(t, offsets, targets.formation.offsets, s.safety_distance_m,
                                          s.vehicle.max_accel_mps2, room)
    run.transitions.append(run.transition.report())
    run.assigner.adopt(t, targets.key, sensed.followers, run.transition.slot_of)
    run.guarded = not run.transition.precondition_holds


def reference(run, t, sensed: Sensed, targets: Targets) -> Reference:
    """Reference stage: on a transition, its CAPT reference; otherwise the assignment stage
    (Kuhn–Munkres on the look-ahead slots, :class:`~swarmshape.sim.matching_policy.Assigner`) and the slot."""
    p_leader, rotation = sensed.p_leader, targets.rotation
    if run.transition is not None and not run.transition.done(t):
        offsets, d_offsets, dd_offsets = run.transition.reference(t)
        return Reference(p_leader + offsets @ rotation.T, sensed.v_leader + d_offsets @ rotation.T,
                         sensed.a_leader + dd_offsets @ rotation.T,
                         p_leader + run.transition.goal_offsets @ rotation.T)
    run.transition = None
    lookahead = run.s.assignment.lookahead_s
    ahead = slot_positions(targets.formation, p_leader, sensed.v_leader, lookahead, targets.yaw)
    slot_of = run.assigner.update(t, targets.key, sensed.followers, sensed.measured, ahead)
    has_slot = slot_of >= 0
    here = slot_positions(targets.formation, p_leader, sensed.v_leader, 0.0, targets.yaw)
    slot_now = np.where(has_slot[:, None], here[np.maximum(slot_of, 0)], np.nan)
    goal = np.where(has_slot[:, None], slot_now, sensed.measured)
    paper_goal = None
    if run.s.control.law == "paper":
        paper_goal = np.where(has_slot[:, None], ahead[np.maximum(slot_of, 0)], sensed.measured + sensed.v_leader * lookahead)
    velocity = np.broadcast_to(sensed.v_leader, goal.shape)
    return Reference(goal, velocity, np.broadcast_to(sensed.a_leader, goal.shape), slot_now, paper_goal)


def control_law(run, t, sensed: Sensed, ref: Reference) -> np.ndarray:
    """Control stage: (N, 3) commanded accelerations, m/s², world — the followers' law towards the
    reference (the paper's law only between transitions), a promoted leader on the plan."""
    accel = np.zeros((run.n, 3))
    followers = sensed.followers
    if ref.paper_goal is not None:
        accel[followers] = paper_law(sensed.measured, sensed.velocity, ref.paper_goal, run.s.assignment.lookahead_s,
                                     run.vehicle, check=False)
    elif run.transition is not None:
        accel[followers] = braking_law(sensed.measured, sensed.velocity, ref.goal, ref.goal_velocity, ref.goal_accel,
                                       run.vehicle, run.gains, check=False)
    else:
        accel[followers] = braking_law(sensed.measured, sensed.velocity, ref.goal, sensed.v_leader, sensed.a_leader,
                                       run.vehicle, run.gains, check=False)
    if run.leader >= 0 and not run.leader_kinematic:  # a promoted leader flies the plan
        plan = run.plan.state(t)
        i = [run.leader]
        accel[i] = braking_law(run.state.position[i], run.state.velocity[i], plan[0][None], plan[1], plan[2],
                               run.vehicle, run.gains, check=False)
    return accel


def safety_filter(run, sensed: Sensed, accel: np.ndarray) -> np.ndarray:
    """Safety stage: the reactive layer (k-d tree pairs) where asked for, or while a transition
    that failed CAPT's precondition has not settled. Returns the (N, 3) accelerations."""
    s = run.s
    followers = sensed.followers
    if run.guarded and run.transition is None:
        error = np.linalg.norm(run.slot_now[followers] - run.state.position[followers], axis=1)
        run.guarded = not bool(np.nanmax(error, initial=0.0) <= s.tolerance_m)
    if not (s.safety.reactive or run.guarded):
        return accel
    flying = np.nonzero(run.alive)[0]
    if flying.size > 1:
        movable = ~((flying == run.leader) & run.leader_kinematic)  # the plan's leader is an obstacle
        accel[flying] = reactive_separation(run.state.position[flying], run.state.velocity[flying], accel[flying],
                                            s.safety_distance_m, s.vehicle.max_accel_mps2, movable, s.control_period_s)
    return accel
