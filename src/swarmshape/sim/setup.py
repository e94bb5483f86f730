"""What a run fixes before its first step: the leader's plan, the vehicle, the formations, the start.

:class:`Setup` is read-only for the whole run (the scenario and what follows from it alone; its one
memo, the formations built so far, only caches what :meth:`Setup.formation` would build again);
:func:`initial_state` draws the start from the scenario's generator. Spares: when a formation has
fewer slots than there are followers (a CSV), :meth:`Setup.formation` appends parking places
``1.1 · 2√2 R`` apart above the formation (:func:`~swarmshape.safety.parking_offsets`), so every
follower always has a place and a loss is a new square problem in which the holes are filled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarmshape.model import GRAVITY_MPS2, LeaderPlan, Scenario, custom_formation, heading_yaw, make_formation, \
    peak_acceleration, plan_leader, slot_positions
from swarmshape.safety import PARKING_SPACING, Authority, BarrierFilter, SafetyLimits, parking_offsets
from swarmshape.sim.actuators import QuadrotorParams
from swarmshape.sim.control import BrakingGains, VehicleParams
from swarmshape.sim.dynamics import GeometricController, Quadrotor, RigidQuadrotorParams, ThrustCone

__all__ = ["Setup", "plan_for", "formation_yaw", "initial_state", "vehicle_notes", "follower_authority",
           "leader_accel_limit", "barrier_filter", "LEADER_SHARE", "DEFAULT_LEADER_ACCEL_MPS2"]

#: With ``safety.filter = "barrier"`` and ``leader.max_accel_mps2`` unset, the leader's plan peaks at this
#: share of the followers' braking authority ``a_b``: its slots then ask no more of the followers than
#: that, the rest is theirs to catch up with, and the pair barrier against the leader keeps ``a_b − a_L``.
LEADER_SHARE = 0.5
DEFAULT_LEADER_ACCEL_MPS2 = 10.0  # m/s²: unset and no barrier filter (the figures of the paper's vehicle)


def follower_authority(scenario: Scenario) -> Authority:
    """What every follower can always do (:class:`~swarmshape.safety.Authority`): inside its thrust
    cone and the control laws' limit, or (``dynamics.thrust_cone = false``) within the laws' limit."""
    limit = law_accel_limit(scenario)
    if not scenario.dynamics.thrust_cone:
        return Authority.from_limit(limit)
    cone = ThrustCone.from_vehicle(scenario.vehicle)
    return Authority.from_cone(cone.max_tilt_rad, cone.min_specific_force_mps2, cone.max_specific_force_mps2, limit)


def leader_accel_limit(scenario: Scenario) -> float:
    """m/s²: the leader plan's peak acceleration: ``leader.max_accel_mps2``; unset, ``LEADER_SHARE·a_b``
    of the followers with ``safety.filter = "barrier"``, else ``DEFAULT_LEADER_ACCEL_MPS2``."""
    if scenario.leader.max_accel_mps2 is not None:
        return scenario.leader.max_accel_mps2
    if scenario.safety.filter != "barrier":
        return DEFAULT_LEADER_ACCEL_MPS2
    return LEADER_SHARE * follower_authority(scenario).braking_mps2


def barrier_filter(scenario: Scenario, control_period_s: float) -> BarrierFilter:
    """The barrier filter of a run: ``D_s``, the hold, the followers' authority, the floor
    (``safety.min_altitude_m``, else the ground), the ceiling, the fence and the downwash metric."""
    from swarmshape.sim.faults import ground_height

    safety = scenario.safety
    floor = safety.min_altitude_m if safety.min_altitude_m is not None else ground_height(scenario)
    return BarrierFilter(scenario.safety_distance_m, control_period_s, follower_authority(scenario), floor_m=floor,
                         ceiling_m=safety.max_altitude_m,
                         fence_m=None if safety.geofence_m is None else tuple(safety.geofence_m),
                         crowd=safety.barrier_crowd, vertical_scale=safety.vertical_scale)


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
                       max_accel_mps2=leader_accel_limit(scenario), arrival_s=leader.arrival_s)


def formation_yaw(scenario: Scenario, formation_name: str, v_leader, previous_yaw: float) -> float:
    """Yaw (rad) of a formation's frame: fixed in the world frame, else the leader's heading."""
    config = scenario.formations[formation_name]
    if config.frame == "world":
        return math.radians(config.yaw_deg)
    return heading_yaw(v_leader, previous_yaw)


@dataclass(frozen=True, eq=False)
class Setup:
    """A scenario's fixed parts: ``plan`` (the leader's), ``vehicle``, ``gains``, ``rotors``,
    ``limits`` (the safety monitor's), ``cone`` (what the vehicles can fly; None: unconstrained),
    ``quadrotor`` (the rigid-body model, None for point masses), ``names`` (formation names in scenario order), the scheduled
    ``losses`` and formation ``events`` sorted by time; ``barrier`` the safety filter (None unless
    ``safety.filter = "barrier"``) and ``leader_accel_mps2`` the plan's peak acceleration."""

    scenario: Scenario
    plan: LeaderPlan
    vehicle: VehicleParams
    gains: BrakingGains
    rotors: QuadrotorParams
    limits: SafetyLimits
    cone: ThrustCone | None
    quadrotor: Quadrotor | None
    names: list
    losses: tuple
    events: tuple
    barrier: BarrierFilter | None = None
    leader_accel_mps2: float = 0.0
    _formations: dict = field(default_factory=dict, repr=False)  # memo of (formation, n_slots)

    @property
    def control_period_s(self) -> float:
        """s: the control period the loop runs, ``control_period_s`` rounded to a multiple of ``dt_s``."""
        return control_steps(self.scenario) * self.scenario.dt_s

    @classmethod
    def from_scenario(cls, s: Scenario) -> "Setup":
        plan = plan_for(s)
        return cls(
            scenario=s, plan=plan,
            vehicle=VehicleParams(s.vehicle.mass_kg, law_accel_limit(s), s.vehicle.max_speed_mps),
            gains=BrakingGains(s.control.position_gain_per_s, s.control.velocity_gain_per_s, s.control.braking_fraction,
                               s.control.vertical_share),
            rotors=QuadrotorParams(s.vehicle.thrust_coefficient, s.vehicle.drag_coefficient, s.vehicle.arm_length_m,
                                   s.vehicle.max_rotor_speed_radps),
            limits=SafetyLimits(s.safety_distance_m, s.safety.max_speed_mps, s.safety.max_accel_mps2,
                                s.safety.min_altitude_m, s.safety.max_altitude_m, s.safety.vertical_scale),
            cone=ThrustCone.from_vehicle(s.vehicle) if s.dynamics.thrust_cone else None,
            quadrotor=quadrotor_for(s) if s.dynamics.model == "quadrotor" else None,
            names=list(s.formations), losses=tuple(sorted(s.faults.losses, key=lambda e: e.at_s)),
            events=tuple(sorted(s.events, key=lambda e: e.at_s)),
            barrier=barrier_filter(s, control_steps(s) * s.dt_s) if s.safety.filter == "barrier" else None,
            leader_accel_mps2=leader_peak_accel(plan))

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


QUADROTOR_INNER_STEP_S = 0.004  # s: the quadrotor's default inner step at most (250 Hz)


def control_steps(scenario: Scenario) -> int:
    """Integration steps per control period: ``control_period_s / dt_s`` rounded, at least 1."""
    return max(1, int(round(scenario.control_period_s / scenario.dt_s)))


def quadrotor_inner_step(scenario: Scenario) -> float:
    """The quadrotor's inner step, s: ``dynamics.inner_step_s``, else the longest step of at most
    ``QUADROTOR_INNER_STEP_S`` that divides ``dt_s``."""
    if scenario.dynamics.inner_step_s is not None:
        return scenario.dynamics.inner_step_s
    return scenario.dt_s / math.ceil(scenario.dt_s / QUADROTOR_INNER_STEP_S - 1e-9)


def quadrotor_for(scenario: Scenario) -> Quadrotor:
    """The rigid-body quadrotor of a scenario: ``[vehicle]``'s mass and rotor constants, the
    ``[dynamics]`` inertia, motor lag and rotor drag, idling rotors giving ``min_specific_thrust_mps2``,
    and a geometric controller within ``vehicle.max_tilt_deg``."""
    v, d = scenario.vehicle, scenario.dynamics
    params = RigidQuadrotorParams.from_vehicle(
        v.mass_kg, v.thrust_coefficient, v.drag_coefficient, v.arm_length_m, v.max_rotor_speed_radps,
        inertia_kgm2=None if d.inertia_kgm2 is None else np.diag(d.inertia_kgm2).tolist(),
        motor_time_constant_s=d.motor_time_constant_s, rotor_drag_rate_per_s=d.rotor_drag_per_s,
        min_rotor_speed_radps=math.sqrt(v.min_specific_thrust_mps2 * v.mass_kg / (4 * v.thrust_coefficient)),
        name=scenario.name)
    controller = GeometricController.for_vehicle(params, max_tilt_rad=math.radians(v.max_tilt_deg))
    return Quadrotor(params, controller, control_period_s=control_steps(scenario) * scenario.dt_s,
                     inner_step_s=quadrotor_inner_step(scenario))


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


def leader_peak_accel(plan: LeaderPlan) -> float:
    """m/s²: the largest ``|a|`` of the leader's plan (a cubic: at one of its ends; 0 after arrival)."""
    return peak_acceleration(plan.start_position, plan.start_velocity, plan.target_position, plan.target_velocity,
                             plan.arrival_s)


def law_accel_limit(scenario: Scenario) -> float:
    """The acceleration limit (m/s²) the control laws plan with: ``vehicle.max_accel_mps2``, and
    with the thrust cone no more than it gives from hover in every direction (so the braking law
    brakes with what the vehicle really has)."""
    a_max = scenario.vehicle.max_accel_mps2
    if not scenario.dynamics.thrust_cone:
        return a_max
    return min(a_max, *ThrustCone.from_vehicle(scenario.vehicle).reachable_mps2().values())


def vehicle_notes(scenario: Scenario) -> list[str]:
    """Remarks on a scenario's vehicle that are not errors: an ``a_max`` the thrust cone cannot
    give from hover (sideways, up or down) is cut to what it can."""
    if not scenario.dynamics.thrust_cone:
        return []
    reach = ThrustCone.from_vehicle(scenario.vehicle).reachable_mps2()
    a_max, law_limit = scenario.vehicle.max_accel_mps2, law_accel_limit(scenario)
    notes = []
    short = {way: value for way, value in reach.items() if value < a_max}
    if short:
        ways = ", ".join(f"{value:.1f} m/s² {way}" for way, value in short.items())
        notes.append(f"vehicle.max_accel_mps2 = {a_max:g} m/s² is beyond the thrust cone (tilt <= "
                     f"{scenario.vehicle.max_tilt_deg:g} deg): from hover it gives {ways}; the control laws plan "
                     f"with {law_limit:.1f} m/s² and commands are cut to the cone")
    hovering = scenario.leader.start_m == scenario.leader.target_m
    leader_limit = leader_accel_limit(scenario)
    if scenario.leader.max_accel_mps2 is None and scenario.safety.filter == "barrier" and not hovering:
        notes.append(f"leader.max_accel_mps2 unset: the leader's plan keeps within {leader_limit:.2f} m/s², "
                     f"{LEADER_SHARE:g} of the followers' braking authority a_b = "
                     f"{follower_authority(scenario).braking_mps2:.2f} m/s² (the rest is theirs to catch up with)")
    elif leader_limit > law_limit and not hovering:
        notes.append(f"leader.max_accel_mps2 = {leader_limit:g} m/s² is more than the followers "
                     f"can fly ({law_limit:.1f} m/s²): they fall behind their slots while the leader accelerates")
    elif scenario.safety.filter == "barrier" and not hovering \
            and leader_limit >= follower_authority(scenario).braking_mps2:
        notes.append(f"leader.max_accel_mps2 = {leader_limit:g} m/s² is not below the followers' braking authority "
                     f"a_b = {follower_authority(scenario).braking_mps2:.2f} m/s²: a follower near the leader cannot "
                     f"out-brake it (the barrier against the leader may be infeasible; unset it to derive one)")
    drag = scenario.dynamics.rotor_drag_per_s if scenario.dynamics.model == "quadrotor" else 0.0
    if drag > 0:
        top = GRAVITY_MPS2 * math.tan(math.radians(scenario.vehicle.max_tilt_deg)) / drag
        fastest = max(scenario.leader.start_speed_mps, scenario.leader.target_speed_mps)
        if fastest > top:
            notes.append(f"dynamics.rotor_drag_per_s = {drag:g} /s holds a quadrotor within {scenario.vehicle.max_tilt_deg:g} "
                         f"deg of tilt to about {top:.0f} m/s in level flight (g tan(tilt) / drag), and the leader flies "
                         f"{fastest:g} m/s: the followers fall behind for good (rotor_drag_per_s = 0 for the paper's "
                         "drag-free vehicle)")
    return notes
