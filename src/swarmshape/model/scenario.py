"""Scenario schema (pydantic), TOML loading and the built-in scenarios.

A scenario file is TOML; every key is checked: unknown keys, wrong types, NaN or infinite
numbers, non-positive spacings, masses, limits and time steps, and too few drones are reported
as one line per problem, naming the field (``ScenarioError``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Scenario", "ScenarioError", "load_scenario", "builtin_scenarios", "resolve_scenario"]

# Installed wheels carry the files inside the package; a source checkout has them at the top.
_PACKAGE = Path(__file__).resolve().parents[1]  # swarmshape/
SCENARIO_DIR = next((d for d in (_PACKAGE / "scenarios", _PACKAGE.parents[1] / "scenarios") if d.is_dir()),
                    _PACKAGE / "scenarios")
BUILTIN = {"exp1": "exp1-v-formation.toml", "exp2": "exp2-circle-to-lines.toml", "show16k": "show16k.toml"}

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vector = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class ScenarioError(ValueError):
    """A scenario that does not validate; ``problems`` holds one line per bad field."""

    def __init__(self, problems: list[str], source: str = "scenario"):
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems))


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class SwarmConfig(_Model):
    n_drones: Annotated[int, Field(ge=2, strict=True)]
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
    max_rotor_speed_radps: Positive = 1500.0


class LeaderConfig(_Model):
    start_m: Vector
    start_speed_mps: NonNegative
    target_m: Vector
    target_speed_mps: NonNegative
    max_accel_mps2: Positive = 10.0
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


class ControlConfig(_Model):
    law: Literal["braking", "paper"] = "braking"
    position_gain_per_s: Positive = 2.0
    velocity_gain_per_s: Positive = 8.0
    braking_fraction: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.7


class EventConfig(_Model):
    at_s: NonNegative
    formation: str


class SafetyConfig(_Model):
    """Limits checked by the safety monitor (unset: not checked) and the reactive separation layer."""

    max_speed_mps: Positive | None = None
    max_accel_mps2: Positive | None = None
    min_altitude_m: Finite | None = None
    max_altitude_m: Finite | None = None
    reactive: bool = False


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
    leader: LeaderConfig
    assignment: AssignmentConfig = AssignmentConfig()
    control: ControlConfig = ControlConfig()
    formations: dict[str, FormationConfig]
    events: list[EventConfig] = []
    safety: SafetyConfig = SafetyConfig()
    faults: FaultsConfig = FaultsConfig()
    link: LinkConfig = LinkConfig()
    wind: WindConfig = WindConfig()

    @field_validator("control_period_s", "record_period_s")
    @classmethod
    def _not_below_dt(cls, value, info):
        dt = info.data.get("dt_s")
        if dt is not None and value < dt * (1 - 1e-9):
            raise ValueError(f"must be >= dt_s ({dt})")
        return value

    @model_validator(mode="after")
    def _cross_checks(self):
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


def read_scenario_data(path: str | Path) -> dict:
    """Parse a TOML scenario file into a dict (not yet validated)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError([f"cannot read: {error.strerror}"], str(path)) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError([f"not valid TOML: {error}"], str(path)) from None


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply ``key.path=value`` overrides (value in TOML syntax, bare words as strings) to a copy."""
    import copy

    data = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ScenarioError([f"--set {item!r}: expected key.path=value"])
        try:
            value = tomllib.loads(f"v = {raw.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw.strip()
        node = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ScenarioError([f"--set {key}: {part} is not a table"])
        node[parts[-1]] = value
    return data


def load_scenario(path: str | Path, overrides: list[str] = ()) -> Scenario:
    """Read and validate a TOML scenario file, with optional ``key=value`` overrides."""
    path = Path(path)
    data = apply_overrides(read_scenario_data(path), list(overrides))
    scenario = scenario_from_dict(data, str(path))
    return _resolve_csv_paths(scenario, path.parent)


def _resolve_csv_paths(scenario: Scenario, base: Path) -> Scenario:
    formations = {}
    for name, formation in scenario.formations.items():
        if formation.path and not Path(formation.path).is_absolute():
            formation = formation.model_copy(update={"path": str(base / formation.path)})
        formations[name] = formation
    return scenario.model_copy(update={"formations": formations})


def builtin_scenarios() -> dict[str, Path]:
    """Built-in scenario names and their files."""
    return {name: SCENARIO_DIR / file for name, file in BUILTIN.items()}


def resolve_scenario(name_or_path: str, overrides: list[str] = ()) -> Scenario:
    """A built-in name (``exp1``, ``exp2``) or a TOML path -> validated :class:`Scenario`."""
    builtin = builtin_scenarios()
    if name_or_path in builtin:
        return load_scenario(builtin[name_or_path], overrides)
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError([f"no such file, and not a built-in scenario ({', '.join(builtin)})"], name_or_path)
    return load_scenario(path, overrides)



def make_formation(config: FormationConfig, n_slots: int, name: str = "formation"):
    """Build the :class:`~swarmshape.model.formations.Formation` a config describes, with ``n_slots`` slots.

    A ``csv`` formation reads its offsets (m, formation frame; columns x, y, z; ``#`` comments and
    one header line allowed) and keeps all of them whatever ``n_slots`` is: with more slots than
    followers the first rows are filled first, with fewer the extra followers are spares (no slot;
    the simulation parks them above the formation, and they take a slot when a drone is lost).
    """
    formation = _template(config, n_slots, name)
    if not config.centre and not any(config.offset_m):
        return formation
    from swarmshape.model.formations import custom_formation

    offsets = formation.offsets - (formation.offsets.mean(axis=0) if config.centre else 0.0) + config.offset_m
    return custom_formation(offsets, name=formation.name)


def _template(config: FormationConfig, n_slots: int, name: str):
    from swarmshape.model import formations as f

    if config.shape == "v":
        return f.v_formation(n_slots, angle_deg=config.angle_deg, layers=config.layers,
                             layer_spacing_m=config.layer_spacing_m, spacing_m=config.spacing_m)
    if config.shape == "circle":
        return f.circle_formation(n_slots, layers=config.layers, layer_spacing_m=config.layer_spacing_m,
                                  radius_m=config.radius_m, radius_step_m=config.radius_step_m)
    if config.shape == "lines":
        return f.lines_formation(n_slots, lines=config.lines, line_spacing_m=config.line_spacing_m,
                                 spacing_m=config.spacing_m)
    if config.shape == "grid":
        return f.grid_formation(n_slots, columns=config.columns, spacing_m=config.spacing_m)
    if config.shape == "sphere":
        return f.sphere_formation(n_slots, radius_m=config.radius_m)
    if config.shape == "torus":
        return f.torus_formation(n_slots, radius_m=config.radius_m, tube_radius_m=config.tube_radius_m)
    return f.custom_formation(read_points_csv(config.path, f"formations.{name}.path"), name=name)


def _numeric_row(line: str) -> bool:
    try:
        [float(x) for x in line.split(",")]
    except ValueError:
        return False
    return True


def read_points_csv(path: str, field: str):
    """Points (K, 3), m, from a CSV of x, y, z rows (``#`` comments and one header line allowed)."""
    import numpy as np

    try:
        with open(path, encoding="utf-8") as handle:
            lines = [line for line in handle if line.strip() and not line.lstrip().startswith("#")]
    except OSError as error:
        raise ScenarioError([f"{field}: cannot read {path}: {error.strerror}"]) from None
    if lines and not _numeric_row(lines[0]):
        lines = lines[1:]  # a header (not "any letter": 1.5e+01 is a number)
    try:
        offsets = np.array([[float(x) for x in line.split(",")] for line in lines], dtype=float)
    except ValueError as error:
        raise ScenarioError([f"{field}: not numeric CSV ({error})"]) from None
    if offsets.ndim != 2 or offsets.shape[0] == 0 or offsets.shape[1] != 3 or not np.isfinite(offsets).all():
        raise ScenarioError([f"{field}: expected rows of 3 finite numbers x, y, z"])
    return offsets
