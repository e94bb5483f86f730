"""The stages of one control step, each a function of what it reads returning what it writes.

One control step of :func:`swarmshape.sim.simulate` is (``sim/loop.py`` calls them in this order
and is the only place that stores their outputs)::

    apply_faults -> (link) -> sense -> choose_formation -> plan_transition
                 -> match (the matching policy) -> reference -> control_law -> safety_filter

Faults come before sensing because a lost leader sends nothing. Every stage works on ``(K, 3)``
arrays and costs at most O(N log N) per step (k-d trees for neighbours; the assignment is the
sparse certified solver from 1,000 drones, warm-started). Their outputs are small frozen records:
:class:`Fleet`, :class:`Faults`, :class:`Sensed`, :class:`Targets`, :class:`Reference`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmshape.model import GRAVITY_MPS2, slot_positions, yaw_rotation
from swarmshape.safety import plan_safe_transition, reactive_separation
from swarmshape.sim.control import braking_law, paper_law
from swarmshape.sim.faults import promote_follower, random_losses
from swarmshape.sim.setup import Setup, formation_yaw

__all__ = ["Fleet", "Faults", "Sensed", "Targets", "Reference", "apply_faults", "leader_truth", "sense",
           "choose_formation", "plan_transition", "lookahead_slots", "transition_reference", "slot_reference",
           "control_law", "still_guarded", "safety_filter", "leader_accel_bounds", "lost_accel_bounds", "tracking_error", "matched_positions"]

_TIME_SLACK_S = 1e-9  # an event scheduled at t happens at the control step at t despite rounding


@dataclass(frozen=True, eq=False)
class Fleet:
    """Who flies and who leads: ``alive`` (N,) bool; ``leader`` the leading drone (-1: none);
    ``leader_kinematic`` whether it flies the plan exactly (drone 0 before any failover);
    ``lost_leader`` ``(t_s, position (3,) m)`` of a lost leader awaiting promotion, else None."""

    alive: np.ndarray
    leader: int = 0
    leader_kinematic: bool = True
    lost_leader: tuple | None = None

    def followers(self) -> np.ndarray:
        """(K,) swarm ids of the flying drones other than the leader."""
        mask = self.alive.copy()
        if self.leader >= 0:
            mask[self.leader] = False
        return np.nonzero(mask)[0]


@dataclass(frozen=True, eq=False)
class Faults:
    """The faults stage's output: the new ``fleet``, how many scheduled losses are now past
    (``losses_done``) and the fault ``records`` of this step (dicts, as in ``summary.json``)."""

    fleet: Fleet
    losses_done: int
    records: tuple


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
    formation (slots, then parking places from ``n_slots`` on), the yaw of its frame (rad) and
    that rotation (3, 3)."""

    name: str
    key: tuple
    formation: object
    n_slots: int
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


def apply_faults(fleet: Fleet, setup: Setup, losses_done: int, t: float, position: np.ndarray,
                 rng: np.random.Generator) -> Faults:
    """Faults stage: scheduled losses due by ``t`` (``setup.losses[losses_done:]``), random losses
    (``rng``), a lost leader, and the promotion of the follower closest to the lost leader's last
    position after ``faults.failover_delay_s``. ``position`` (N, 3) m, world."""
    config = setup.scenario.faults
    lost, done = [], losses_done
    while done < len(setup.losses) and setup.losses[done].at_s <= t + _TIME_SLACK_S:
        lost += [i for i in setup.losses[done].lose if fleet.alive[i]]
        done += 1
    lost += random_losses(config.loss_rate_per_s, setup.scenario.control_period_s, np.nonzero(fleet.alive)[0],
                          rng).tolist()
    lost = sorted(set(lost))
    alive, leader, kinematic, lost_leader, records = fleet.alive, fleet.leader, fleet.leader_kinematic, \
        fleet.lost_leader, []
    if lost:
        alive = alive.copy()
        alive[lost] = False
        leader_lost = leader in lost
        records.append({"at_s": t, "lost": lost, "leader_lost": bool(leader_lost), "new_leader": None})
        if leader_lost:
            lost_leader, leader, kinematic = (t, position[leader].copy()), -1, False
    fleet = Fleet(alive, leader, kinematic, lost_leader)
    if leader < 0 and lost_leader is not None:
        since, last_position = lost_leader
        followers = fleet.followers()
        if t >= since + config.failover_delay_s - _TIME_SLACK_S and followers.size:
            fleet = Fleet(alive, promote_follower(position, followers, last_position), kinematic, None)
            records.append({"at_s": t, "lost": [], "leader_lost": False, "new_leader": fleet.leader,
                            "time_without_leader_s": t - since})
    return Faults(fleet, done, tuple(records))


def leader_truth(fleet: Fleet, setup: Setup, t: float, position, velocity, accel):
    """The leader's true position, velocity, acceleration (m, m/s, m/s², world): the plan while
    it flies the plan, else the promoted drone's state; None while leaderless."""
    if fleet.leader < 0:
        return None
    if fleet.leader_kinematic:
        return setup.plan.state(t)
    i = fleet.leader
    return position[i], velocity[i], accel[i]


def sense(estimate, followers: np.ndarray, position, velocity, noise_m: float, rng: np.random.Generator) -> Sensed:
    """Sense stage: the followers' estimate of the leader (``LeaderLink.estimate``: p, v, a, age)
    and their own positions (N, 3) measured with Gaussian noise of ``noise_m`` m from ``rng``."""
    p_leader, v_leader, a_leader, _ = estimate
    measured = position[followers]
    if noise_m > 0:
        measured = measured + noise_m * rng.standard_normal(measured.shape)
    return Sensed(p_leader, v_leader, a_leader, followers, measured, velocity[followers])


def choose_formation(setup: Setup, t: float, sensed: Sensed, leader: int, previous_yaw: float) -> Targets:
    """Formation stage: the formation of the latest event, sized for the followers (parking
    places for spares), and the yaw of its frame."""
    s = setup.scenario
    name = s.formation
    for event in setup.events:
        if event.at_s <= t + _TIME_SLACK_S:
            name = event.formation
    key = (name, leader, tuple(sensed.followers.tolist()))
    count = s.n_followers if s.faults.on_loss == "priority" else sensed.followers.size
    formation, n_slots = setup.formation(name, count, sensed.followers.size)
    yaw = formation_yaw(s, name, sensed.v_leader, previous_yaw)
    return Targets(name, key, formation, n_slots, yaw, yaw_rotation(yaw))


def plan_transition(setup: Setup, t: float, sensed: Sensed, targets: Targets):
    """Transition stage (safe mode): a CAPT plan (:class:`~swarmshape.safety.SafeTransition`) from
    the measured positions to the formation, in the formation's frame, timed for the acceleration
    the control laws may use (``setup.vehicle``: within the thrust cone)."""
    s = setup.scenario
    offsets = (sensed.measured - sensed.p_leader) @ targets.rotation
    room = s.vehicle.max_speed_mps - float(np.linalg.norm(sensed.v_leader))
    return plan_safe_transition(t, offsets, targets.formation.offsets, s.safety_distance_m,
                                setup.vehicle.max_accel_mps2, room,  # what the laws may use: within the cone
                                tracking_margin_m=s.assignment.tracking_margin_m,
                                vertical_scale=s.safety.vertical_scale)


def lookahead_slots(targets: Targets, sensed: Sensed, lookahead_s: float) -> np.ndarray:
    """(M, 3) slots around the leader's projected position ``p_L + v_L·Δt`` (the paper's Step 1)."""
    return slot_positions(targets.formation, sensed.p_leader, sensed.v_leader, lookahead_s, targets.yaw)


def transition_reference(transition, t: float, sensed: Sensed, targets: Targets) -> Reference:
    """Reference stage during a transition: its CAPT reference, rotated into the world frame."""
    p_leader, rotation = sensed.p_leader, targets.rotation
    offsets, d_offsets, dd_offsets = transition.reference(t)
    return Reference(p_leader + offsets @ rotation.T, sensed.v_leader + d_offsets @ rotation.T,
                     sensed.a_leader + dd_offsets @ rotation.T, p_leader + transition.goal_offsets @ rotation.T)


def matched_positions(sensed: Sensed, lookahead_s: float, compare: str) -> np.ndarray:
    """(K, 3) m, world: what the look-ahead slots are matched with — the measured positions now
    (``compare = "paper"``, the paper's Step 1) or predicted at ``t + lookahead_s`` (``"predicted"``)."""
    if compare == "paper":
        return sensed.measured
    return sensed.measured + sensed.velocity * lookahead_s


def tracking_error(ref: Reference, sensed: Sensed) -> tuple[float, float]:
    """How far the followers are from their reference positions now, m: the largest distance
    ``max |e_i|`` and the spread ``max |e_i - ē|`` of the errors ``e_i = p_i - ref_i`` about their
    mean (0, 0 for none)."""
    if sensed.followers.size == 0:
        return 0.0, 0.0
    error = sensed.measured - ref.goal
    spread = error - error.mean(axis=0)
    return (float(np.sqrt(np.einsum("ij,ij->i", error, error).max())),
            float(np.sqrt(np.einsum("ij,ij->i", spread, spread).max())))


def slot_reference(targets: Targets, sensed: Sensed, slot_of: np.ndarray, ahead: np.ndarray, lookahead_s: float,
                   paper_law_goal: bool) -> Reference:
    """Reference stage between transitions: each follower's assigned slot ``slot_of`` (K,) now (a
    follower without one holds its place); with ``paper_law_goal`` also the paper law's goal, the
    slot at ``t + Δt`` in ``ahead`` (M, 3)."""
    has_slot = slot_of >= 0
    here = slot_positions(targets.formation, sensed.p_leader, sensed.v_leader, 0.0, targets.yaw)
    slot_now = np.where(has_slot[:, None], here[np.maximum(slot_of, 0)], np.nan)
    goal = np.where(has_slot[:, None], slot_now, sensed.measured)
    paper_goal = None
    if paper_law_goal:
        paper_goal = np.where(has_slot[:, None], ahead[np.maximum(slot_of, 0)],
                              sensed.measured + sensed.v_leader * lookahead_s)
    velocity = np.broadcast_to(sensed.v_leader, goal.shape)
    return Reference(goal, velocity, np.broadcast_to(sensed.a_leader, goal.shape), slot_now, paper_goal)


def control_law(setup: Setup, t: float, fleet: Fleet, sensed: Sensed, ref: Reference, position, velocity) -> np.ndarray:
    """Control stage: (N, 3) commanded accelerations, m/s², world — the followers' law towards the
    reference (the paper's law only between transitions), a promoted leader on the plan."""
    accel = np.zeros((fleet.alive.size, 3))
    followers = sensed.followers
    multirotor = setup.cone is not None or setup.quadrotor is not None  # caps its command vertical part first
    if ref.paper_goal is not None:
        accel[followers] = paper_law(sensed.measured, sensed.velocity, ref.paper_goal,
                                     setup.scenario.assignment.lookahead_s, setup.vehicle, check=False)
    else:
        accel[followers] = braking_law(sensed.measured, sensed.velocity, ref.goal, ref.goal_velocity, ref.goal_accel,
                                       setup.vehicle, setup.gains, vertical_first=multirotor, check=False)
    if fleet.leader >= 0 and not fleet.leader_kinematic:  # a promoted leader flies the plan
        plan = setup.plan.state(t)
        i = [fleet.leader]
        accel[i] = braking_law(position[i], velocity[i], plan[0][None], plan[1], plan[2], setup.vehicle, setup.gains,
                               vertical_first=multirotor, check=False)
    return accel


def still_guarded(guarded: bool, in_transition: bool, slot_now, position, followers, tolerance_m: float) -> bool:
    """Whether the reactive layer stays on after a transition that failed CAPT's precondition:
    until every follower is within ``tolerance_m`` m of its slot ``slot_now`` (N, 3)."""
    if not guarded or in_transition:
        return guarded
    error = np.linalg.norm(slot_now[followers] - position[followers], axis=1)
    return not bool(np.nanmax(error, initial=0.0) <= tolerance_m)


def lost_accel_bounds(count: int):
    """``(centre (L, 3), radius (L,))`` m/s², world: the ball the filter takes each of ``count`` lost
    drones' acceleration in over the next hold: within g of −g (falling freely, or at rest on the
    ground). Not covered: the step in which one touches down (:func:`~swarmshape.sim.faults.fall` stops
    it within one integration step, an impulse of ``2·|v_z|/dt``); bounding it as an acceleration would
    make every drone within hundreds of metres of a landing one brake, so a follower right above a
    touchdown point is outside the theorem (the monitor still checks it)."""
    centre = np.zeros((count, 3))
    centre[:, 2] = -GRAVITY_MPS2
    return centre, np.full(count, GRAVITY_MPS2)


def leader_accel_bounds(plan, t: float, hold_s: float):
    """``(centre (3,), radius)`` m/s², world: a ball holding the plan's acceleration over ``[t, t + hold_s]``
    (the cubic's acceleration is linear in time before arrival and 0 after: both ends, and 0 when
    arrival falls inside)."""
    start, end = plan.state(t)[2], plan.state(t + hold_s)[2]
    centre = 0.5 * (start + end)
    radius = 0.5 * float(np.linalg.norm(end - start))
    if t < plan.arrival_s <= t + hold_s:  # the plan's state at arrival is already the level flight's (a = 0)
        before = plan.state(plan.arrival_s * (1 - 1e-12))[2]
        centre = start
        radius = max(float(np.linalg.norm(before - start)), float(np.linalg.norm(start)))
    return centre, radius + 1e-9


def safety_filter(setup: Setup, t: float, fleet: Fleet, guarded: bool, accel: np.ndarray, position, velocity,
                  proven: bool = False):
    """Safety stage (``safety.filter``): the barrier filter (:class:`~swarmshape.safety.BarrierFilter`:
    every flying follower's command changed as little as possible so that no pair, floor, ceiling or
    fence barrier breaks within the hold; the plan's leader and lost drones are obstacles), or the
    reactive layer (k-d tree pairs) where asked for or while ``guarded``, or nothing. While a safe
    transition whose CAPT precondition holds flies (``proven``), its own proof covers the step and the
    barrier stays out of it (its braking distances would pull drones off CAPT's references).
    Returns ``(accel (N, 3) m/s² world, FilterStep or None)``."""
    s = setup.scenario
    if setup.barrier is not None:
        if proven:
            return accel, None
        movable = fleet.alive.copy()
        centre = np.zeros((movable.size, 3))
        spread = np.zeros(movable.size)
        lost = ~fleet.alive
        centre[lost], spread[lost] = lost_accel_bounds(int(lost.sum()))
        if fleet.leader >= 0 and fleet.leader_kinematic:
            movable[fleet.leader] = False
            centre[fleet.leader], spread[fleet.leader] = leader_accel_bounds(setup.plan, t, setup.control_period_s)
        step = setup.barrier.apply(position, velocity, accel, movable, centre, spread)
        return step.accel, step
    if not (s.safety.filter == "reactive" or guarded):
        return accel, None
    flying = np.nonzero(fleet.alive)[0]
    if flying.size > 1:
        accel = accel.copy()
        movable = ~((flying == fleet.leader) & fleet.leader_kinematic)
        accel[flying] = reactive_separation(position[flying], velocity[flying], accel[flying], s.safety_distance_m,
                                            s.vehicle.max_accel_mps2, movable, s.control_period_s)
    return accel, None
