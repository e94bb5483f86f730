"""The scenario schema (pydantic): every key of a scenario file, its unit, default and check.

Unknown keys, wrong types, NaN or infinite numbers, non-positive spacings, masses, limits and time
steps, and too few drones are reported as one line per problem, naming the field
(:class:`ScenarioError`).
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

__all__ = ["Scenario", "ScenarioError", "scenario_from_dict", "GRAVITY_MPS2", "SwarmConfig", "VehicleConfig",
           "DynamicsConfig", "LeaderConfig", "FormationConfig", "AssignmentConfig", "ControlConfig", "EventConfig",
           "SafetyConfig", "LossEvent", "FaultsConfig", "LinkConfig", "WindConfig", "WorldConfig"]

GRAVITY_MPS2 = 9.80665  # m/s², standard gravity

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vector = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class ScenarioError(ValueError):
    """A scenario that does not validate; ``problems`` holds one line per bad field."""

    def __init__(self, problems: list[str], source: str = "scenario"):
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems))


def _admits_bool(annotation) -> bool:
    """Whether a field annotated ``annotation`` takes ``true`` / ``false`` (bool, or a union holding it)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return any(_admits_bool(member) for member in typing.get_args(annotation))
    return annotation is bool


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_boolean_for_a_number(cls, value, info):
        """``true`` / ``false`` only where a field is a boolean: the lax mode would read ``--set
        vehicle.max_tilt_deg=true`` as 1 deg (pydantic turns a bool into 1.0 or 0.0)."""
        annotation = cls.model_fields[info.field_name].annotation
        if isinstance(value, bool) and not _admits_bool(annotation):
            raise ValueError(f"expected {_kind(annotation)}, got {str(value).lower()}")
        return value


def _kind(annotation) -> str:
    """A short name of what a field takes, for an error line."""
    text = str(getattr(annotation, "__name__", annotation))
    return "a number" if text in ("float", "int") else f"a value of type {text}"


#: The most drones a scenario may have: 4x the largest run measured (show25k), where a run holds about
#: 1 GB (README, Show scale); beyond it the arrays alone outgrow a workstation (a traceback from the
#: allocator before this bound: 10^11 drones asked for 2.18 TiB)
MAX_DRONES = 100_000


class SwarmConfig(_Model):
    n_drones: Annotated[int, Field(ge=2, le=MAX_DRONES, strict=True)]
    initial: Literal["cloud", "formation"] = "cloud"
    initial_spread_m: NonNegative = 200.0


class VehicleConfig(_Model):
    mass_kg: Positive = 5.0
    max_accel_mps2: Positive = 100.0
    max_speed_mps: Positive = 400.0
    gravity_compensation: bool = True
    # the X-quadrotor behind the point mass (swarmshape.sim.actuators.QuadrotorParams)
    thrust_coefficient: Positive = 2.0e-4  # N s^2: rotor thrust k_f ω^2
    drag_coefficient: Positive = 3.0e-6  # N m s^2: rotor yaw torque k_m ω^2
    arm_length_m: Positive = 0.25
    max_rotor_speed_radps: Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)] = 1500.0  # rad/s
    # the thrust cone (swarmshape.sim.dynamics.point_mass.ThrustCone): what a thrust-only vehicle can fly
    max_tilt_deg: Annotated[float, Field(gt=0, lt=90, allow_inf_nan=False)] = 45.0  # deg from vertical
    #: m/s²: the least thrust per unit mass along z (idling rotors); a drone sinks at most at g minus this
    min_specific_thrust_mps2: Positive = 2.0

    @model_validator(mode="after")
    def _rotors_hold_it_up(self):
        most = 4 * self.thrust_coefficient * self.max_rotor_speed_radps ** 2 / self.mass_kg
        if most <= GRAVITY_MPS2:
            raise ValueError(f"max_rotor_speed_radps: the rotors give at most 4·k_f·ω_max²/m = {most:.3g} m/s², "
                             f"not enough to hover (g = {GRAVITY_MPS2} m/s²)")
        if self.min_specific_thrust_mps2 >= min(most, GRAVITY_MPS2):
            raise ValueError(f"min_specific_thrust_mps2: must be below g ({GRAVITY_MPS2}) and the rotors' "
                             f"{most:.3g} m/s², got {self.min_specific_thrust_mps2}")
        return self


class DynamicsConfig(_Model):
    #: "point_mass": the paper's model, flying only what its thrust cone allows unless
    #: ``thrust_cone = false`` (the paper exactly: any acceleration up to a_max, even downwards);
    #: "quadrotor": the rigid body (swarmshape.sim.dynamics.quadrotor) under a geometric attitude
    #: controller and a priority mixer, built from [vehicle]'s rotor constants and the keys below
    model: Literal["point_mass", "quadrotor"] = "point_mass"
    thrust_cone: bool = True
    #: s: controller, mixer and RK4 step of the quadrotor; must divide dt_s. Default: the longest
    #: step of at most 4 ms (250 Hz) that divides dt_s
    inner_step_s: Positive | None = None
    motor_time_constant_s: Positive = 0.02  # s: first-order motor lag (RotorPy: Hummingbird 5 ms, Crazyflie 72 ms)
    #: kg m²: the body's principal moments (x, y, z); default diag(0.255, 0.255, 0.50)·m·arm²
    inertia_kgm2: Annotated[list[Positive], Field(min_length=3, max_length=3)] | None = None
    #: 1/s: linear rotor drag at hover, 4·k_d·ω_hover/m (Crazyflie 0.24, Hummingbird 0.45)
    rotor_drag_per_s: NonNegative = 0.3

    @model_validator(mode="after")
    def _quadrotor_has_its_cone(self):
        if self.model == "quadrotor" and not self.thrust_cone:
            raise ValueError("thrust_cone: a quadrotor always flies within its thrust cone (set model = 'point_mass')")
        moments = self.inertia_kgm2
        if moments is not None and any(2 * m > sum(moments) * (1 + 1e-12) for m in moments):
            raise ValueError(f"inertia_kgm2: principal moments {moments} are no rigid body's: each must be at most "
                             "the sum of the other two")
        return self


class LeaderConfig(_Model):
    start_m: Vector
    start_speed_mps: NonNegative
    target_m: Vector
    target_speed_mps: NonNegative
    #: m/s²: the plan's peak acceleration. Unset: with ``safety.filter = "barrier"`` half the followers'
    #: braking authority (what they can follow with room to catch up, swarmshape.sim.setup.leader_accel_limit),
    #: else 10 m/s²
    max_accel_mps2: Positive | None = None
    arrival_s: Positive | None = None
    #: "along_path": both velocities point from start to target; "level": the target velocity is
    #: horizontal (same heading), so the leader does not keep descending after arrival.
    target_direction: Literal["along_path", "level"] = "along_path"

    @model_validator(mode="after")
    def _distinct(self):
        if self.start_m == self.target_m and (self.start_speed_mps > 0 or self.target_speed_mps > 0):
            raise ValueError("target_m must differ from start_m (the leader's speeds point along start -> target), "
                             "or both speeds be 0 (a hovering leader, as in a show)")
        return self


class FormationConfig(_Model):
    shape: Literal["v", "circle", "lines", "grid", "sphere", "torus", "csv"]
    frame: Literal["heading", "world"] = "heading"
    yaw_deg: Finite = 0.0
    angle_deg: Annotated[float, Field(gt=0, lt=180, allow_inf_nan=False)] = 60.0
    layers: Annotated[int, Field(ge=1, strict=True)] = 3
    layer_spacing_m: Positive = 50.0
    spacing_m: Positive = 100.0
    radius_m: Positive = 200.0
    radius_step_m: NonNegative = 200.0
    lines: Annotated[int, Field(ge=1, strict=True)] = 3
    line_spacing_m: Positive = 50.0
    columns: Annotated[int, Field(ge=1, strict=True)] = 10
    tube_radius_m: Positive = 50.0  # torus: radius of the tube (radius_m is the ring's)
    path: str | None = None
    #: place the template: "centre" moves its slots' centroid to the leader first, then every slot
    #: is shifted by offset_m (m, formation frame) — e.g. a take-off grid on the ground below a leader
    centre: bool = False
    offset_m: Vector = [0.0, 0.0, 0.0]

    @model_validator(mode="after")
    def _csv_needs_path(self):
        if self.shape == "csv" and not self.path:
            raise ValueError("shape 'csv' needs path = 'offsets.csv'")
        return self


class AssignmentConfig(_Model):
    objective: Literal["sum", "sum_squared", "bottleneck"] = "sum"
    transform: Literal["exact", "paper"] = "exact"
    policy: Literal["every_step", "on_change"] = "every_step"
    hysteresis_m: NonNegative = 0.0  # m: a new optimum must shorten the total (sum), root-sum-square (sum_squared) or longest (bottleneck) distance by more
    lookahead_s: Positive = 1.0
    transition: Literal["direct", "safe"] = "direct"
    #: what the slots at t + lookahead_s are matched with: "paper" — the drones' positions now (the
    #: paper's Step 1); "predicted" — their positions predicted at t + lookahead_s (p + v·Δt), so a
    #: drone on its slot is 0 from it and lines along the heading no longer tie exactly
    compare: Literal["paper", "predicted"] = "paper"
    #: m: a safe transition is planned for the safety distance plus twice this margin, so that its
    #: proof covers followers whose tracking errors spread up to the margin (the plan reports the
    #: spread it tolerates, ``tolerated_spread_m``, and the run the spread measured); dense
    #: formations leave little room (show16k's 3 m grid: 0.037 m) and past it the plan's
    #: precondition fails and the reactive layer takes over
    tracking_margin_m: NonNegative = 0.0


class ControlConfig(_Model):
    law: Literal["braking", "paper"] = "braking"
    position_gain_per_s: Positive = 2.0
    velocity_gain_per_s: Positive = 8.0
    braking_fraction: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.7
    #: share of a_max a multirotor's vertical command keeps when the cap would starve it (0: the
    #: whole vector capped, direction kept; 1: full vertical priority); see swarmshape.sim.control
    vertical_share: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.8


class EventConfig(_Model):
    at_s: NonNegative
    formation: str


class SafetyConfig(_Model):
    """Limits checked by the safety monitor (unset: not checked) and the safety filter of every control step."""

    max_speed_mps: Positive | None = None
    max_accel_mps2: Positive | None = None
    #: m (world z): the floor the monitor checks; with ``filter = "barrier"`` a barrier keeps every
    #: follower above it (unset: the ground, ``world.ground_z_m``)
    min_altitude_m: Finite | None = None
    #: m (world z): the ceiling, checked and (``filter = "barrier"``) held alike
    max_altitude_m: Finite | None = None
    #: The safety filter of every control step: "barrier" (braking barriers for pairs, floor, ceiling
    #: and fence, kept in discrete time: swarmshape.safety.barrier), "reactive" (the heuristic
    #: braking layer, swarmshape.safety.reactive), "none" (the paper: nothing between the control law
    #: and the vehicle, except the reactive layer while a safe transition's precondition fails)
    filter: Literal["barrier", "reactive", "none"] = "barrier"
    #: Old spelling of ``filter = "reactive"`` (true) kept for existing files; ``filter`` wins when both are set
    reactive: bool = False
    #: How many neighbours a follower may have to brake for at once: each pair barrier counts on a_b/k of
    #: its braking authority (swarmshape.safety.barrier). Larger: earlier braking, fewer conflicts in dense
    #: crowds, slower recoveries and more stalls (2: a drone between two others, a fast one closing on a pair
    #: that is itself braking, still has authority left: Experiment 2's reconfiguration needs it)
    barrier_crowd: Annotated[float, Field(ge=1, le=64, allow_inf_nan=False)] = 1.0
    #: s: a follower the barrier filter holds back with no progress to its slot for this long is reported as stalled
    stall_s: Positive = 5.0
    #: deg: a stalled follower's correction is turned this far to the right until it makes progress
    #: again (the tie-break, swarmshape.safety.filter_log.sideways); 0: reported only
    stall_turn_deg: Annotated[float, Field(ge=0, le=90, allow_inf_nan=False)] = 60.0
    #: The ratio of the vertical to the horizontal safety radius (downwash): pairs must keep
    #: sqrt(Δx² + Δy² + (Δz/s)²) >= safety_distance_m, an ellipsoid s times as tall as it is wide. Used
    #: alike by the barrier filter, the monitor (so ``swarmshape check``) and safe (CAPT) transitions;
    #: ``check-show --vertical-scale`` for shows. Crazyswarm's demos: 3 (0.125·(1, 1, 3) m); 1: spheres
    vertical_scale: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 1.0
    #: m, world: an optional box the barrier filter keeps followers in, [x_min, x_max, y_min, y_max]
    geofence_m: Annotated[list[Finite], Field(min_length=4, max_length=4)] | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if self.reactive and "filter" not in self.model_fields_set:
            object.__setattr__(self, "filter", "reactive")
        if self.min_altitude_m is not None and self.max_altitude_m is not None \
                and self.min_altitude_m >= self.max_altitude_m:
            raise ValueError(f"min_altitude_m: the floor {self.min_altitude_m:g} m must be below the ceiling "
                             f"max_altitude_m = {self.max_altitude_m:g} m")
        if self.geofence_m is not None:
            x_min, x_max, y_min, y_max = self.geofence_m
            if not (x_min < x_max and y_min < y_max):
                raise ValueError(f"geofence_m: must be [x_min, x_max, y_min, y_max] with x_min < x_max and "
                                 f"y_min < y_max, got {self.geofence_m}")
        return self


class LossEvent(_Model):
    at_s: NonNegative
    lose: Annotated[list[Annotated[int, Field(ge=0, strict=True)]], Field(min_length=1)]


class FaultsConfig(_Model):
    losses: list[LossEvent] = []
    loss_rate_per_s: NonNegative = 0.0
    failover_delay_s: NonNegative = 0.5
    #: After a loss: "regenerate" the formation for the new count, or "priority": keep every slot
    #: of the full formation and fill the most important ones (template order: nearest the
    #: leader first; see swarmshape.sim.matching_policy.slot_priority).
    on_loss: Literal["regenerate", "priority"] = "regenerate"


class LinkConfig(_Model):
    delay_s: NonNegative = 0.0
    loss_probability: Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)] = 0.0
    position_noise_m: NonNegative = 0.0


class WorldConfig(_Model):
    #: m (world z): the ground, where lost drones fall to and rest. Unset: z = 0, or the lower of
    #: the leader's start and target when one is below 0 (swarmshape.sim.faults.ground_height)
    ground_z_m: Finite | None = None


class WindConfig(_Model):
    constant_mps2: Vector = [0.0, 0.0, 0.0]
    gust_mps2: NonNegative = 0.0
    gust_time_s: Positive = 2.0


class Scenario(_Model):
    """Every parameter of one simulation run (see ``scenarios/*.toml`` for documented examples)."""

    name: str
    seed: Annotated[int, Field(ge=0, strict=True)] = 0
    duration_s: Positive
    dt_s: Positive = 0.01
    control_period_s: Positive = 0.05
    record_period_s: Positive = 0.1
    tolerance_m: Positive = 1.0
    safety_distance_m: Positive = 5.0
    tracked_follower: Annotated[int, Field(ge=1, strict=True)] = 1
    formation: str
    swarm: SwarmConfig
    vehicle: VehicleConfig = VehicleConfig()
    dynamics: DynamicsConfig = DynamicsConfig()
    leader: LeaderConfig
    assignment: AssignmentConfig = AssignmentConfig()
    control: ControlConfig = ControlConfig()
    formations: dict[str, FormationConfig]
    events: list[EventConfig] = []
    safety: SafetyConfig = SafetyConfig()
    faults: FaultsConfig = FaultsConfig()
    link: LinkConfig = LinkConfig()
    wind: WindConfig = WindConfig()
    world: WorldConfig = WorldConfig()

    @field_validator("control_period_s", "record_period_s")
    @classmethod
    def _not_below_dt(cls, value, info):
        dt = info.data.get("dt_s")
        if dt is not None and value < dt * (1 - 1e-9):
            raise ValueError(f"must be >= dt_s ({dt})")
        if dt is not None and abs(value / dt - round(value / dt)) > 1e-6:
            raise ValueError(f"must be a whole number of dt_s steps ({dt} s), got {value} s "
                             f"({value / dt:.4g} steps)")
        return value

    @model_validator(mode="after")
    def _cross_checks(self):
        for name in ("start_m", "target_m"):
            z = getattr(self.leader, name)[2]
            if self.safety.min_altitude_m is not None and z < self.safety.min_altitude_m:
                raise ValueError(f"safety.min_altitude_m: the floor {self.safety.min_altitude_m:g} m is above the "
                                 f"leader's {name} (z = {z:g} m)")
            if self.safety.max_altitude_m is not None and z > self.safety.max_altitude_m:
                raise ValueError(f"safety.max_altitude_m: the ceiling {self.safety.max_altitude_m:g} m is below the "
                                 f"leader's {name} (z = {z:g} m)")
        fence = self.safety.geofence_m
        if fence is not None:
            for name in ("start_m", "target_m"):
                x, y, _ = getattr(self.leader, name)
                if not (fence[0] <= x <= fence[1] and fence[2] <= y <= fence[3]):
                    raise ValueError(f"safety.geofence_m: {fence} does not contain the leader's {name} {getattr(self.leader, name)}")
        names = set(self.formations)
        if self.formation not in names:
            raise ValueError(f"formation: {self.formation!r} is not among formations ({', '.join(sorted(names))})")
        for k, event in enumerate(self.events):
            if event.formation not in names:
                raise ValueError(f"events.{k}.formation: {event.formation!r} is not among formations")
        for k, loss in enumerate(self.faults.losses):
            bad = [i for i in loss.lose if i >= self.swarm.n_drones]
            if bad:
                raise ValueError(f"faults.losses.{k}.lose: drone ids {bad} not below n_drones ({self.swarm.n_drones})")
        if self.tracked_follower >= self.swarm.n_drones:
            raise ValueError(f"tracked_follower: {self.tracked_follower} is not a follower id (1..{self.swarm.n_drones - 1})")
        inner = self.dynamics.inner_step_s
        if inner is not None and self.dt_s / inner > 1e5:
            raise ValueError(f"dynamics.inner_step_s: {inner:g} s makes more than 100,000 inner steps per dt_s "
                             f"({self.dt_s:g} s)")
        if inner is not None and abs(self.dt_s / inner - round(self.dt_s / inner)) > 1e-9 * self.dt_s / inner:
            raise ValueError(f"dynamics.inner_step_s: {inner:g} s does not divide dt_s ({self.dt_s:g} s)")
        ground = self.world.ground_z_m
        if ground is not None and ground > min(self.leader.start_m[2], self.leader.target_m[2]):
            raise ValueError(f"world.ground_z_m: {ground:g} m is above the leader's start or target "
                             f"(z = {self.leader.start_m[2]:g}, {self.leader.target_m[2]:g} m)")
        if self.duration_s / self.dt_s > 5e7:
            raise ValueError("dt_s: more than 5e7 steps; raise dt_s or shorten duration_s")
        return self

    @property
    def n_followers(self) -> int:
        return self.swarm.n_drones - 1


def _problems(error: ValidationError) -> list[str]:
    lines = []
    for item in error.errors():
        field = ".".join(str(p) for p in item["loc"])
        message = item["msg"].removeprefix("Value error, ")
        if not field:  # cross-field checks name their field in the message
            lines.append(message)
            continue
        named = message.split(":", 1)[0]
        if item["type"] == "value_error" and named.isidentifier():  # a section's check naming its own key
            lines.append(f"{field}.{message}")
            continue
        if item["type"] == "extra_forbidden":
            message = "unknown key"
        elif item["type"] == "finite_number":
            message = f"must be a finite number, got {item.get('input')!r}"
        lines.append(f"{field}: {message}")
    return lines


def scenario_from_dict(data: dict, source: str = "scenario") -> Scenario:
    """Validate a dict (parsed TOML) into a :class:`Scenario` or raise :class:`ScenarioError`."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as error:
        raise ScenarioError(_problems(error), source) from None
