"""Leader guidance, control laws, actuators and dynamics."""

import numpy as np
import pytest

from swarmshape.sim.actuators import GRAVITY_MPS2, QuadrotorParams, attitude_from_thrust, rotor_speeds, thrust_vector
from swarmshape.sim.control import BrakingGains, VehicleParams, braking_law, paper_law
from swarmshape.sim.dynamics import SwarmState, step
from swarmshape.model.leader import peak_acceleration, plan_leader


def test_leader_reaches_target_position_and_velocity_within_limit():
    p0, v0 = np.array([0, 0, 5000.0]), np.array([0, 0, 0.0])
    p1 = np.array([4000, 6000, 0.0])
    direction = (p1 - p0) / np.linalg.norm(p1 - p0)
    v0, v1 = 200 * direction, 100 * direction
    plan = plan_leader(p0, v0, p1, v1, max_accel_mps2=10.0)
    position, velocity, _ = plan.state(plan.arrival_s)
    np.testing.assert_allclose(position, p1, atol=1e-6)
    np.testing.assert_allclose(velocity, v1, atol=1e-9)
    np.testing.assert_allclose(plan.state(0)[0], p0)
    times = np.linspace(0, plan.arrival_s, 2001)
    accel = np.array([plan.state(t)[2] for t in times])
    assert np.linalg.norm(accel, axis=1).max() <= 10.0 + 1e-9
    assert peak_acceleration(p0, v0, p1, v1, plan.arrival_s - 0.01) > 10.0  # shortest time
    # velocity is the derivative of position
    h = 1e-4
    numeric = (plan.state(12.0 + h)[0] - plan.state(12.0 - h)[0]) / (2 * h)
    np.testing.assert_allclose(numeric, plan.state(12.0)[1], rtol=1e-6)
    # after arrival: constant target velocity
    np.testing.assert_allclose(plan.state(plan.arrival_s + 10)[0], p1 + 10 * v1, atol=1e-6)


def test_leader_given_arrival_too_fast_is_an_error():
    with pytest.raises(ValueError, match="leader.arrival_s"):
        plan_leader([0, 0, 0], [0, 0, 0], [1000, 0, 0], [0, 0, 0], max_accel_mps2=1.0, arrival_s=5.0)


def test_paper_law_matches_formula_and_caps():
    params = VehicleParams(max_accel_mps2=10.0)
    position = np.array([[0, 0, 0.0], [0, 0, 0.0]])
    velocity = np.array([[0, 0, 0.0], [1, 0, 0.0]])
    target = np.array([[1, 0, 0.0], [1000, 0, 0.0]])
    accel = paper_law(position, velocity, target, 1.0, params)
    # drone 0: v_des = 1 m/s, |Δv|/Δt = 1 m/s^2 < a_max -> exactly 1 m/s^2 along x
    np.testing.assert_allclose(accel[0], [1.0, 0, 0], atol=1e-8)
    # drone 1: saturated at a_max along v_des - v
    np.testing.assert_allclose(accel[1], [10.0, 0, 0], atol=1e-8)


def test_braking_law_respects_limit_and_holds_slot():
    rng = np.random.default_rng(0)
    params = VehicleParams(max_accel_mps2=50.0)
    position = rng.normal(0, 500, (200, 3))
    velocity = rng.normal(0, 100, (200, 3))
    accel = braking_law(position, velocity, np.zeros((200, 3)), np.zeros(3), np.zeros(3), params)
    assert np.linalg.norm(accel, axis=1).max() <= 50.0 + 1e-9
    # at the slot, moving with it: only the feed-forward acceleration remains
    slot_v, slot_a = np.array([100.0, 0, 0]), np.array([0, 1.0, 0])
    a = braking_law(np.zeros((1, 3)), slot_v[None], np.zeros((1, 3)), slot_v, slot_a, params)
    np.testing.assert_allclose(a[0], slot_a)


def test_braking_law_keeps_the_vertical_part_first():
    """A follower that cannot keep up sideways still brakes its descent: the cap keeps a_z first."""
    params = VehicleParams(max_accel_mps2=7.8)
    position, velocity = np.array([[0.0, 0.0, 50.0]]), np.array([[0.0, 0.0, -40.0]])   # 50 m above, falling fast
    slot_accel = np.array([-10.0, 0.0, 0.0])                                         # the leader brakes harder
    full = braking_law(position, velocity, np.zeros((1, 3)), np.zeros(3), slot_accel, params,
                       BrakingGains(vertical_share=1.0))
    assert full[0, 2] == pytest.approx(7.8) and abs(full[0, 0]) < 1e-6  # full vertical priority: all upward
    accel = braking_law(position, velocity, np.zeros((1, 3)), np.zeros(3), slot_accel, params)  # share 0.8
    assert accel[0, 2] >= 0.8 * 7.8 and np.linalg.norm(accel[0]) == pytest.approx(7.8)
    slow = np.array([[0.0, 0.0, -23.0]])  # just faster than the braking curve: a small vertical part
    gentle = braking_law(position, slow, np.zeros((1, 3)), np.zeros(3), slot_accel, params)
    vertical = 8.0 * (-np.sqrt(2 * 0.7 * 7.8 * 50.0) + 23.0)  # k_v (v_cmd - v), not rescaled: it fits
    assert gentle[0, 2] == pytest.approx(vertical) and -7.8 < vertical < 0
    assert gentle[0, 0] == pytest.approx(-np.sqrt(7.8**2 - vertical**2))  # the horizontal part gets the rest
    plain = braking_law(position, slow, np.zeros((1, 3)), np.zeros(3), slot_accel, params, vertical_first=False)
    assert vertical < plain[0, 2] < 0  # the whole-vector cap starves it


def test_experiment_2_followers_do_not_dive_below_their_lines():
    """Experiment 2 with the thrust cone: the circle 100 m above descends to lines level with the
    leader while the leader brakes at 10 m/s² (more than the cone gives); capping the whole vector
    starved the vertical braking and followers fell 963 m below the leader."""
    from swarmshape.model import resolve_scenario
    from swarmshape.sim.loop import simulate

    result = simulate(resolve_scenario("exp2", ["duration_s=50", "swarm.n_drones=40"]))
    below = result.position[:, 1:, 2] - result.position[:, :1, 2]
    assert below.min() > -150.0  # 83 m with the default vertical share 0.8 (40 drones)


@pytest.mark.parametrize("law", ["paper", "braking"])
def test_single_follower_converges_and_braking_does_not_overshoot(law):
    params = VehicleParams(max_accel_mps2=20.0)
    state = SwarmState(0.0, np.array([[-500.0, 0, 0]]), np.zeros((1, 3)))
    dt, overshoot = 0.01, 0.0
    for k in range(6000):
        if k % 5 == 0:
            if law == "paper":
                a = paper_law(state.position, state.velocity, np.zeros((1, 3)), 1.0, params)
            else:
                a = braking_law(state.position, state.velocity, np.zeros((1, 3)), np.zeros(3), np.zeros(3), params)
        state = step(state, a, dt)
        overshoot = max(overshoot, state.position[0, 0])
    assert abs(state.position[0, 0]) < 0.1
    if law == "braking":
        assert overshoot < 0.5
    else:
        assert overshoot > 100.0  # the paper's law overshoots under saturation (262 m here)


def test_dynamics_exact_for_constant_acceleration_and_speed_cap():
    state = SwarmState(0.0, np.zeros((2, 3)), np.array([[1.0, 0, 0], [0, 2.0, 0]]))
    accel = np.array([[0, 0, 3.0], [1.0, 0, 0]])
    for _ in range(100):
        state = step(state, accel, 0.01)
    t = 1.0
    expected = np.array([[1.0 * t, 0, 1.5 * t * t], [0.5 * t * t, 2.0 * t, 0]])
    np.testing.assert_allclose(state.position, expected, atol=1e-12)
    assert state.t == pytest.approx(1.0)
    capped = step(state, np.array([[0, 0, 1000.0], [0, 0, 0]]), 1.0, max_speed_mps=5.0)
    assert np.linalg.norm(capped.velocity, axis=1).max() == pytest.approx(5.0)


def test_thrust_attitude_and_rotor_speeds():
    accel = np.array([[0, 0, 0.0], [GRAVITY_MPS2, 0, 0]])
    force = thrust_vector(accel, 2.0, gravity_compensation=True)
    np.testing.assert_allclose(force[0], [0, 0, 2 * GRAVITY_MPS2])
    np.testing.assert_allclose(thrust_vector(accel, 2.0, False)[1], [2 * GRAVITY_MPS2, 0, 0])
    thrust, roll, pitch = attitude_from_thrust(force, 0.0)
    assert roll[0] == pytest.approx(0) and pitch[0] == pytest.approx(0)
    assert pitch[1] == pytest.approx(np.pi / 4) and roll[1] == pytest.approx(0, abs=1e-12)
    # flying north (yaw 90 deg) and accelerating north is also pure pitch
    _, roll_n, pitch_n = attitude_from_thrust(np.array([[0, 1.0, 1.0]]), np.pi / 2)
    assert pitch_n[0] == pytest.approx(np.pi / 4) and roll_n[0] == pytest.approx(0, abs=1e-12)
    # accelerating east while heading north is pure roll to the right: body z turned towards -y (left is +y)
    _, roll_e, pitch_e = attitude_from_thrust(np.array([[1.0, 0, 1.0]]), np.pi / 2)
    assert roll_e[0] == pytest.approx(np.pi / 4) and pitch_e[0] == pytest.approx(0, abs=1e-12)


def _hover_omega(accel, mass_kg, params):
    """rad/s: each of the four rotors for the specific force a + g ẑ with no torque, in closed form:
    4 k_f ω² = m |a + g ẑ|."""
    specific = np.asarray(accel, float) + [0.0, 0.0, GRAVITY_MPS2]
    return np.sqrt(mass_kg * np.linalg.norm(specific, axis=-1) / (4 * params.thrust_coefficient))


def test_rotor_speeds_tilt_and_saturation_in_closed_form():
    """Hover, climbing, sinking, sideways, and a command no rotor can give: every rotor at
    sqrt(m |a + g| / (4 k_f)), the tilt the angle of a + g ẑ from vertical, saturated past ω_max."""
    from swarmshape.sim import actuator_commands

    params, mass = QuadrotorParams(), 2.0
    accel = np.array([[0, 0, 0.0], [0, 0, 6.0], [0, 0, -6.0], [GRAVITY_MPS2, 0, 0], [3.0, -4.0, 2.0], [0, 0, 1000.0]])
    omega, saturated, tilt = actuator_commands(accel, mass, 0.3, params)
    expected = _hover_omega(accel, mass, params)
    assert expected[0] == pytest.approx(np.sqrt(2.0 * 9.80665 / 8e-4))  # hover: 156.6 rad/s
    np.testing.assert_allclose(omega[:5], np.repeat(expected[:5, None], 4, axis=1), rtol=1e-12)
    assert expected[5] > params.max_rotor_speed_radps  # 1,000 m/s² up: 1,589 rad/s of 1,500
    assert saturated.tolist() == [False] * 5 + [True] and (omega[5] == params.max_rotor_speed_radps).all()
    specific = accel + [0.0, 0.0, GRAVITY_MPS2]
    angle = np.arctan2(np.hypot(specific[:, 0], specific[:, 1]), specific[:, 2])
    np.testing.assert_allclose(tilt, angle, atol=1e-12)
    assert tilt[3] == pytest.approx(np.pi / 4) and tilt[4] == pytest.approx(np.arctan2(5.0, 2.0 + GRAVITY_MPS2))
    # a torque speeds up the rotors that give it: roll left raises the left rotors (0, 1), by the mixer's arm
    omega_roll, _ = rotor_speeds(np.array([mass * GRAVITY_MPS2]), params, np.array([[0.1, 0.0, 0.0]]))
    arm = params.arm_length_m / np.sqrt(2)
    left = np.sqrt(mass * GRAVITY_MPS2 / (4 * params.thrust_coefficient) + 0.1 / (4 * params.thrust_coefficient * arm))
    np.testing.assert_allclose(omega_roll[0, :2], left, rtol=1e-12)


@pytest.mark.parametrize("call,message", [
    (lambda p, v: braking_law(p, v, np.zeros((3, 3)), np.zeros(3), np.zeros(3), VehicleParams()), "position: drone 1"),
    (lambda p, v: paper_law(v, p, np.zeros((3, 3)), 1.0, VehicleParams()), "velocity: drone 1"),
    (lambda p, v: step(SwarmState(0.0, p, v), np.zeros((3, 3)), 0.01), "position: drone 1"),
    (lambda p, v: step(SwarmState(0.0, v, v), np.zeros((3, 3)), 0.0), "dt: must be a positive"),
    (lambda p, v: step(SwarmState(0.0, v, v), np.zeros((2, 3)), 0.01), "velocity|accel"),
])
def test_non_finite_or_bad_state_names_the_drone(call, message):
    position = np.zeros((3, 3))
    position[1, 2] = np.inf
    velocity = np.zeros((3, 3))
    with pytest.raises(ValueError, match=message):
        call(position, velocity)


def test_every_run_drives_the_actuator_chain(tmp_path, capsys):
    """Every frame's fastest rotor, the run's fastest rotor and largest tilt, and its saturated
    drone-steps, against the closed forms from the recorded accelerations (every control step is
    recorded here: record_period_s = control_period_s)."""
    import json

    from swarmshape.cli import main
    from swarmshape.model import resolve_scenario
    from swarmshape.sim.loop import simulate

    short = ["duration_s=2.0", "swarm.n_drones=12", "record_period_s=0.05"]
    result = simulate(resolve_scenario("exp1", short))
    params, mass = QuadrotorParams(), 5.0
    achieved, command = np.asarray(result.accel_achieved)[:, 1:], np.asarray(result.accel)[:, 1:]
    expected = _hover_omega(achieved, mass, params)  # the point mass holds attitude: no torque, four equal rotors
    np.testing.assert_allclose(result.rotor_speed_max[:, 1:], expected, rtol=1e-12)
    assert np.isnan(result.rotor_speed_max[:, 0]).all()  # the plan's leader flies its plan: no vehicle figures
    actuators = result.summary()["actuators"]
    assert actuators["drone_steps"] == 11 * 41 == expected.size
    assert actuators["max_rotor_speed_radps"] == pytest.approx(expected.max(), rel=1e-12)
    specific = achieved + [0.0, 0.0, GRAVITY_MPS2]
    tilt = np.degrees(np.arctan2(np.hypot(specific[..., 0], specific[..., 1]), specific[..., 2]))
    assert actuators["max_tilt_deg"] == pytest.approx(tilt.max(), abs=1e-9)
    assert 30.0 < tilt.max() <= result.scenario.vehicle.max_tilt_deg + 1e-9  # the V's turns tilt it up to the cone
    # saturated: a command asking more than all four rotors at ω_max give (|a + g| > 4 k_f ω_max² / m)
    f_max = 4 * params.thrust_coefficient * params.max_rotor_speed_radps ** 2 / mass
    asked = np.linalg.norm(command + [0.0, 0.0, GRAVITY_MPS2], axis=2)
    assert actuators["saturated_drone_steps"] == int((asked > f_max).sum())
    # a weaker rotor (700 rad/s: f_max = 78 m/s²) under the paper's unconstrained vehicle (up to 100 m/s²) must saturate
    out = tmp_path / "weak"
    main(["run", "exp1", "--quiet", "--no-figures", "--out", str(out), "--set", "vehicle.max_rotor_speed_radps=700.0",
          "--set", "dynamics.thrust_cone=false"] + [x for o in short for x in ("--set", o)])
    summary = json.loads((out / "summary.json").read_text())
    weak = np.load(out / "trajectories.npz")
    wanted = _hover_omega(weak["accel_achieved_mps2"][:, 1:], mass, params)
    over = wanted > 700.0
    assert over.any() and summary["actuators"]["saturated_drone_steps"] == int(over.sum())
    assert summary["actuators"]["saturated_fraction"] == pytest.approx(over.mean())
    np.testing.assert_allclose(weak["rotor_speed_max_radps"][:, 1:], np.minimum(wanted, 700.0), rtol=1e-12)
    assert summary["actuators"]["max_rotor_speed_radps"] == 700.0
    capsys.readouterr()
    main(["check", str(out)])
    report = capsys.readouterr().out
    assert "max rotor speed   700 rad/s of 700" in report
    assert f"saturated         {100 * over.mean():.2f} % of drone-steps ({over.sum()} of {over.size})" in report
