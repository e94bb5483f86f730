"""The thrust cone: what the point mass flies is what a thrust-only vehicle can (issue: flyable quadrotors)."""

import json
import math

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model import GRAVITY_MPS2, ScenarioError, resolve_scenario
from swarmshape.sim import simulate, vehicle_notes
from swarmshape.sim.dynamics import ThrustCone, achieved_acceleration

SHORT = ["duration_s=6.0", "swarm.n_drones=30"]


def _specific_force(accel):
    return accel + np.array([0.0, 0.0, GRAVITY_MPS2])


@pytest.fixture(scope="module")
def coned():
    return simulate(resolve_scenario("exp1", SHORT))


def test_every_flown_acceleration_lies_in_the_cone(coned):
    cone = ThrustCone.from_vehicle(coned.scenario.vehicle)
    force = _specific_force(np.asarray(coned.accel_achieved)[:, 1:])  # followers (drone 0 flies the plan)
    horizontal = np.hypot(force[..., 0], force[..., 1])
    assert (force[..., 2] >= cone.min_specific_force_mps2 - 1e-9).all()
    assert (horizontal <= force[..., 2] * math.tan(cone.max_tilt_rad) + 1e-9).all()
    assert (np.linalg.norm(force, axis=-1) <= cone.max_specific_force_mps2 + 1e-9).all()
    assert coned.actuators["max_tilt_deg"] <= coned.scenario.vehicle.max_tilt_deg + 1e-6


def test_commanded_and_flown_are_both_recorded_and_the_cut_is_counted(coned):
    # the barrier filter keeps every command inside the cone: nothing is cut
    filtered = np.linalg.norm(np.asarray(coned.accel)[:, 1:] - np.asarray(coned.accel_achieved)[:, 1:], axis=-1)
    assert filtered.max() <= 1e-9 and coned.actuators["cut_drone_steps"] == 0
    coned = simulate(resolve_scenario("exp1", SHORT + ["safety.filter=none"]))  # the law's commands, unfiltered
    command, flown = np.asarray(coned.accel)[:, 1:], np.asarray(coned.accel_achieved)[:, 1:]
    cut = np.linalg.norm(command - flown, axis=-1)
    assert (cut > 1e-9).any()  # Experiment 1's assembly asks for more than 45 degrees of tilt
    report = coned.actuators
    assert 0 < report["cut_fraction"] <= 1 and report["cut_drone_steps"] > 0
    assert report["max_cut_mps2"] >= cut.max() - 1e-9  # recorded frames are a subset of the control steps
    np.testing.assert_allclose(np.asarray(coned.thrust), coned.scenario.vehicle.mass_kg * _specific_force(
        np.asarray(coned.accel_achieved)), atol=1e-9)  # the thrust is that of what flew


def test_without_the_cone_the_paper_flies_attitudes_no_quadrotor_can():
    paper = simulate(resolve_scenario("exp1", SHORT + ["dynamics.thrust_cone=false"]))
    np.testing.assert_array_equal(paper.accel, paper.accel_achieved)
    assert paper.actuators["max_tilt_deg"] > 90 and paper.actuators["cut_fraction"] == 0


def test_fewer_rotor_revolutions_change_the_motion():
    """The rotors' limit sets f_max = 4 k_f ω² / m, and what the clipped rotors give is what flies."""
    overrides = SHORT + ["vehicle.max_accel_mps2=30", "vehicle.max_tilt_deg=80"]
    strong = simulate(resolve_scenario("exp1", overrides))
    weak = simulate(resolve_scenario("exp1", overrides + ["vehicle.max_rotor_speed_radps=300"]))
    f_max = 4 * 2.0e-4 * 300.0 ** 2 / 5.0  # 14.4 m/s²
    assert np.linalg.norm(_specific_force(np.asarray(weak.accel_achieved)[:, 1:]), axis=-1).max() <= f_max + 1e-9
    assert np.linalg.norm(_specific_force(np.asarray(strong.accel_achieved)[:, 1:]), axis=-1).max() > f_max + 1.0
    assert np.abs(np.asarray(weak.position) - np.asarray(strong.position)).max() > 1.0
    assert 0.9 * 300 < weak.actuators["max_rotor_speed_radps"] <= 300 + 1e-6  # used up to its limit, never past


def test_achieved_acceleration_leaves_drones_outside_the_cone_alone():
    cone = ThrustCone(math.radians(30), 1.0, 20.0)
    command = np.array([[30.0, 0, 0], [0, 0, -20.0], [1.0, 0, 0]])
    out = achieved_acceleration(command, cone, np.array([True, True, False]))
    np.testing.assert_array_equal(out.accel[2], command[2])
    assert out.cut.tolist() == [True, True, False]
    assert out.thrust_limited.tolist() == [True, False, False]  # |f| of the first is sqrt(30² + g²) > 20
    np.testing.assert_allclose(out.accel[1], [0.0, 0.0, 1.0 - GRAVITY_MPS2])  # falls at most at g - f_min


@pytest.mark.parametrize("override, field", [
    ("vehicle.max_tilt_deg=90", "vehicle.max_tilt_deg"),
    ("vehicle.max_tilt_deg=0", "vehicle.max_tilt_deg"),
    ("vehicle.max_rotor_speed_radps=100", "vehicle.max_rotor_speed_radps: the rotors give at most"),
    ("vehicle.min_specific_thrust_mps2=12", "vehicle.min_specific_thrust_mps2: must be below g"),
])
def test_an_unflyable_vehicle_is_a_one_line_error(override, field, capsys):
    with pytest.raises(ScenarioError) as error:
        resolve_scenario("exp1", [override])
    assert any(problem.startswith(field) for problem in error.value.problems), error.value.problems
    assert main(["run", "exp1", "--set", override, "--quiet", "--no-figures", "--out", "/nonexistent"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_an_a_max_beyond_the_cone_is_said_once(tmp_path, capsys):
    assert len(vehicle_notes(resolve_scenario("exp1"))) == 2  # a_max and the leader's 10 m/s²
    assert vehicle_notes(resolve_scenario("exp1", ["dynamics.thrust_cone=false"])) == []
    assert vehicle_notes(resolve_scenario("exp1", ["vehicle.max_accel_mps2=5", "leader.max_accel_mps2=5",
                                                   "safety.filter=none"])) == []
    fast = vehicle_notes(resolve_scenario("exp1", ["vehicle.max_accel_mps2=5", "leader.max_accel_mps2=5"]))
    assert len(fast) == 1 and "not below the followers' braking authority a_b = 5.00 m/s²" in fast[0]
    assert vehicle_notes(resolve_scenario("show16k")) == []
    drag = vehicle_notes(resolve_scenario("exp2", ["dynamics.model=quadrotor"]))
    assert len(drag) == 3 and "about 33 m/s" in drag[2] and "200 m/s" in drag[2]  # g tan 45° / 0.3
    assert len(vehicle_notes(resolve_scenario("exp2", ["dynamics.model=quadrotor", "dynamics.rotor_drag_per_s=0"]))) == 2
    assert vehicle_notes(resolve_scenario("show16k", ["dynamics.model=quadrotor"])) == []  # 12 m/s: it can
    assert main(["run", "exp1", "--out", str(tmp_path), "--quiet", "--no-figures"] + [f"--set={o}" for o in SHORT]) == 0
    err = capsys.readouterr().err
    assert err.count("beyond the thrust cone") == 1 and "control laws plan with 7.8 m/s²" in err
    assert main(["check", str(tmp_path)]) in (0, 1)
    report = capsys.readouterr().out
    assert "commands cut" in report
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["actuators"]["max_tilt_deg"] <= 45 + 1e-6
    with np.load(tmp_path / "trajectories.npz") as arrays:
        assert arrays["accel_achieved_mps2"].shape == arrays["accel_mps2"].shape


def test_matching_predicted_positions_ends_the_exact_ties_of_lines_along_the_heading():
    """Experiment 2 with the cone: the paper's Step 1 (positions now vs slots one look-ahead ahead) ties
    exactly on the lines and keeps swapping settled drones; predicted positions settle."""
    overrides = ["duration_s=100.0", "safety.filter=none"]  # all 120 drones; direct flight, nothing between
    paper = simulate(resolve_scenario("exp2", overrides + ["assignment.compare=paper"])).summary()
    predicted = simulate(resolve_scenario("exp2", overrides + ["assignment.compare=predicted"])).summary()
    assembled = predicted["phases"][-1]["assembled_s"]
    assert assembled is not None and paper["phases"][-1]["assembled_s"] is None
    assert predicted["close_pairs"] < paper["close_pairs"] / 4  # direct flight: fewer, not none (safe mode for none)
    assert predicted["reassignments"] < 0.6 * paper["reassignments"]  # 1,260 against 2,399 measured
