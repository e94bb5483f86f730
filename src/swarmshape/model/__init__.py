"""What a scenario describes: the schema and its loading, formation templates, the leader's plan.

Core package: no printing, no plotting; it reads only scenario files and CSV shapes.

* :mod:`~swarmshape.model.schema` — :class:`Scenario` (pydantic, every key checked) and
  :class:`ScenarioError` (one line per bad field);
* :mod:`~swarmshape.model.loading` — TOML files, ``key=value`` overrides, built-in scenarios;
* :mod:`~swarmshape.model.formations` — slot offsets of V, circle, lines, grid, sphere, torus and
  CSV shapes, and :func:`slot_positions` (the paper's ``p_L + v_L·Δt + R·d_j``);
* :mod:`~swarmshape.model.leader` — the leader's minimum-jerk plan;
* :mod:`~swarmshape.model.points` — x, y, z rows from a CSV file.
"""

from swarmshape.model.formations import (Formation, circle_formation, custom_formation, grid_formation, heading_yaw,
                                         lines_formation, make_formation, slot_positions, sphere_formation,
                                         torus_formation, v_formation, yaw_rotation)
from swarmshape.model.leader import LeaderPlan, peak_acceleration, plan_leader
from swarmshape.model.loading import (SCENARIO_DIR, TOMLDecodeError, apply_overrides, builtin_scenarios,
                                      load_scenario, parse_toml, read_scenario_data, resolve_scenario)
from swarmshape.model.points import read_points_csv
from swarmshape.model.schema import (GRAVITY_MPS2, AssignmentConfig, ControlConfig, DynamicsConfig, EventConfig,
                                     FaultsConfig, FormationConfig, LeaderConfig, LinkConfig, LossEvent, SafetyConfig,
                                     Scenario, ScenarioError, SwarmConfig, VehicleConfig, WindConfig,
                                     scenario_from_dict)

__all__ = ["Formation", "circle_formation", "custom_formation", "grid_formation", "heading_yaw", "lines_formation",
           "make_formation", "slot_positions", "sphere_formation", "torus_formation", "v_formation", "yaw_rotation",
           "LeaderPlan", "peak_acceleration", "plan_leader", "SCENARIO_DIR", "TOMLDecodeError", "apply_overrides",
           "builtin_scenarios", "load_scenario", "parse_toml", "read_scenario_data", "resolve_scenario",
           "read_points_csv", "GRAVITY_MPS2", "Scenario", "ScenarioError", "scenario_from_dict", "AssignmentConfig",
           "ControlConfig", "DynamicsConfig", "EventConfig", "FaultsConfig", "FormationConfig", "LeaderConfig",
           "LinkConfig", "LossEvent", "SafetyConfig", "SwarmConfig", "VehicleConfig", "WindConfig"]
