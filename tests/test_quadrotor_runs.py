"""Scenarios flown by the rigid-body quadrotor (``dynamics.model = "quadrotor"``), end to end."""

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model import ScenarioError, resolve_scenario
from swarmshape.sim import simulate
from swarmshape.sim.setup import leader_accel_limit, quadrotor_inner_step

QUAD = ["dynamics.model=quadrotor"]
SHOW = ["swarm.n_drones=60", "formations.grid.columns=8", "duration_s=12.0", "formations.sphere.radius_m=12.0",
        "formations.torus.radius_m=12.0", "formations.torus.tube_radius_m=5.0"]


@pytest.fixture(scope="module")
def show():
    return simulate(resolve_scenario("show16k", SHOW + QUAD))


def test_a_quadrotor_show_takes_off_and_stays_apart(show):
    summary = show.summary()
    assert summary["completed"] and summary["close_pairs"] == 0
    assert summary["safety"]["checks"]["separation"]
    assert summary["actuators"]["max_tilt_deg"] <= show.scenario.vehicle.max_tilt_deg + 5.0  # attitude, not command
    z = np.asarray(show.position)[:, 1:, 2]
    assert z[0].max() < 1.0 and z[-1].min() > 20.0  # lifting off the ground grid towards the sphere
    transition = [t for t in summary["transitions"] if t["at_s"] == 5.0][0]  # grid -> sphere
    assert transition["capt_precondition"] and transition["duration_s"] > 10


def test_the_quadrotor_flies_differently_from_the_point_mass(show):
    point_mass = simulate(resolve_scenario("show16k", SHOW))
    difference = np.abs(np.asarray(show.position) - np.asarray(point_mass.position)).max()
    assert 1e-4 < difference < 1.0  # it lags the commands a little (at 4 m/s² and 12 m/s), not wildly
    command, flown = np.asarray(show.accel)[:, 1:], np.asarray(show.accel_achieved)[:, 1:]
    assert np.abs(command - flown).max() > 1e-3  # what flew is the rigid body's, not the command


def test_inner_step_defaults_to_at_most_4_ms_dividing_dt():
    assert quadrotor_inner_step(resolve_scenario("exp2", QUAD)) == pytest.approx(0.01 / 3)
    assert quadrotor_inner_step(resolve_scenario("show16k", QUAD)) == pytest.approx(0.004)


@pytest.mark.parametrize("override, field", [
    ("dynamics.inner_step_s=0.003", "dynamics.inner_step_s: 0.003 s does not divide dt_s"),
    ("dynamics.motor_time_constant_s=0", "dynamics.motor_time_constant_s"),
    ("dynamics.inertia_kgm2=[0.1, 0.0, 0.2]", "dynamics.inertia_kgm2.1"),
    ("dynamics.thrust_cone=false", "dynamics.thrust_cone: a quadrotor always flies within its thrust cone"),
    ("dynamics.inertia_kgm2=[1e300, 1, 1]", "dynamics.inertia_kgm2: principal moments [1e+300, 1.0, 1.0] are no rigid"),
    ("dynamics.inner_step_s=1e-300", "dynamics.inner_step_s: 1e-300 s makes more than 100,000 inner steps"),
    ("vehicle.max_rotor_speed_radps=1e200", "vehicle.max_rotor_speed_radps: Input should be less than or equal"),
])
def test_bad_quadrotor_settings_are_one_line_errors(override, field, capsys):
    with pytest.raises(ScenarioError) as error:
        resolve_scenario("exp2", QUAD + [override])
    assert any(problem.startswith(field) for problem in error.value.problems), error.value.problems
    assert main(["run", "exp2", "--quiet", "--no-figures", "--out", "/nonexistent", "--set", QUAD[0],
                 "--set", override]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_a_quadrotor_run_exports_to_skybrush(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "show16k", "--quiet", "--no-figures", "--out", str(out)]
                + [x for o in SHOW[:2] + ["duration_s=3.0"] + QUAD for x in ("--set", o)]) == 0
    assert main(["export", str(out), "--format", "skybrush", "--out", str(tmp_path / "show.zip")]) == 0
    assert (tmp_path / "show.zip").stat().st_size > 0


def test_safe_transitions_report_how_far_the_vehicles_were_from_the_reference(show, tmp_path, capsys):
    """CAPT's proof assumes perfect tracking: the worst tracking error of each transition is measured."""
    transition = show.summary()["transitions"][1]
    assert transition["at_s"] == 5.0 and 0 < transition["max_tracking_error_m"] < show.scenario.safety_distance_m / 2
    point_mass = simulate(resolve_scenario("show16k", SHOW)).summary()["transitions"][1]
    assert transition["max_tracking_error_m"] > point_mass["max_tracking_error_m"]  # attitude and motor lag
    from swarmshape.io import write_summary

    write_summary(show.summary(), tmp_path)
    main(["check", str(tmp_path)])
    assert "worst tracking error" in capsys.readouterr().out


def test_the_plans_leader_flies_its_plans_acceleration_in_a_quadrotor_run():
    """The leader's recorded acceleration was the rigid body's response to the plan (100.8 m/s² at
    t = 1.05 s in Experiment 1, failing the run's acceleration check); it flies the plan exactly."""
    scenario = resolve_scenario("exp1", QUAD + ["duration_s=1.5", "swarm.n_drones=12"])
    result = simulate(scenario)
    leader = np.linalg.norm(result.accel_achieved[:, 0], axis=1)
    assert leader.max() <= leader_accel_limit(scenario) * (1 + 1e-9)
    assert result.summary()["safety"]["checks"]["acceleration"]
