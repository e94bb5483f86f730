"""What a run fixes before its first step: the leader's plan, the vehicle, the formations, the start.

:class:`Setup` is read-only for the whole run (the scenario and what follows from it alone);
:func:`initial_state` draws the start from the scenario's generator. Spares: when a formation has
fewer slots than there are followers (a CSV), :meth:`Setup.formation` appends parking places
``1.1 · 2√2 R`` apart above the formation (:func:`~swarmshape.safety.parking_offsets`), so every
follower always has a place and a loss is a new square problem in which the holes are filled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmshape.model import LeaderPlan, Scenario, custom_formation, heading_yaw, make_formation, plan_leader, \
    slot_positions
from swarmshape.safety import PARKING_SPACING, SafetyLimits, parking_offsets
from swarmshape.sim.actuators import QuadrotorParams
from swarmshape.sim.control import BrakingGains, VehicleParams

__all__ = ["Setup", "plan_for", "formation_yaw", "initial_state"]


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


def formation_yaw(scenario: Scenario, formation_name: str, v_leader, previous_yaw: float) -> float:
    """Yaw (rad) of a formation's frame: fixed in the world frame, else the leader's heading."""
    config = scenario.formations[formation_name]
    if config.frame == "world":
        return math.radians(config.yaw_deg)
    return heading_yaw(v_leader, previous_yaw)


@dataclass(frozen=True, eq=False)
class Setup:
    """A scenario's fixed parts: ``plan`` (the leader's), ``vehicle``, ``gains``, ``rotors``,
    ``limits`` (the safety monitor's), ``names`` (formation names in scenario order), the scheduled
    ``losses`` and formation ``events`` sorted by time."""

    scenario: Scenario
    plan: LeaderPlan
    vehicle: VehicleParams
    gains: BrakingGains
    rotors: QuadrotorParams
    limits: SafetyLimits
    names: list
    losses: tuple
    events: tuple
    _formations: dict = field(default_factory=dict, repr=False)  # memo of (formation, n_slots)

    @classmethod
    def from_scenario(cls, s: Scenario) -> "Setup":
        return cls(
            scenario=s, plan=plan_for(s),
            vehicle=VehicleParams(s.vehicle.mass_kg, s.vehicle.max_accel_mps2, s.vehicle.max_speed_mps),
            gains=BrakingGains(s.control.position_gain_per_s, s.control.velocity_gain_per_s, s.control.braking_fraction),
            rotors=QuadrotorParams(s.vehicle.thrust_coefficient, s.vehicle.drag_coefficient, s.vehicle.arm_length_m,
                                   s.vehicle.max_rotor_speed_radps),
            limits=SafetyLimits(s.safety_distance_m, s.safety.max_speed_mps, s.safety.max_accel_mps2,
                                s.safety.min_altitude_m, s.safety.max_altitude_m),
            names=list(s.formations), losses=tuple(sorted(s.faults.losses, key=lambda e: e.at_s)),
            events=tuple(sorted(s.events, key=lambda e: e.at_s)))

    def formation(self, name: str, count: int, n_followers: int):
        """``(formation, n_slots)``: formation ``name`` for ``count`` slots, with parking places for
        spares after its ``n_slots`` slots when it has fewer slots than ``n_followers``."""
        key = (name, count, n_followers)
        if key not in self._formations:
            formation = make_formation(self.scenario.formations[name], count, name)
            n_slots = formation.offsets.shape[0]
            if n_followers > n_slots:
                parking = parking_offsets(formation.offsets, n_followers - n_slots,
                                          PARKING_SPACING * math.sqrt(2) * self.scenario.safety_distance_m)
                formation = custom_formation(np.vstack([formation.offsets, parking]), name=name)
            self._formations[key] = (formation, n_slots)
        return self._formations[key]


def initial_state(scenario: Scenario, plan: LeaderPlan, rng: np.random.Generator):
    """Start positions and velocities (N, 3), m and m/s, world: drone 0 on the plan, the followers
    in a Gaussian cloud around it or scattered around their formation's slots, at its velocity."""
    n = scenario.swarm.n_drones
    p_leader, v_leader, _ = plan.state(0.0)
    position, velocity = np.empty((n, 3)), np.empty((n, 3))
    position[0], velocity[0] = p_leader, v_leader
    if scenario.swarm.initial == "cloud":
        position[1:] = p_leader + scenario.swarm.initial_spread_m * rng.standard_normal((n - 1, 3))
    else:
        formation = make_formation(scenario.formations[scenario.formation], n - 1, scenario.formation)
        yaw = formation_yaw(scenario, scenario.formation, v_leader, 0.0)
        slots = slot_positions(formation, p_leader, v_leader, 0.0, yaw)
        position[1:] = slots[: n - 1] + scenario.swarm.initial_spread_m * rng.standard_normal((n - 1, 3))
    velocity[1:] = v_leader
    return position, velocity
