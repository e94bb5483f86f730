"""The rigid-body quadrotor: against RotorPy 3.0.0, hover, step size, mixer, thrust cone, tracking, bad input."""

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmshape.sim.dynamics.attitude_control import (
    GeometricController, attitude_control, mix, project_to_thrust_cone, rotation_matrices)
from swarmshape.sim.dynamics.quadrotor import Quadrotor, QuadrotorState, integrate
from swarmshape.sim.dynamics.quadrotor_params import GRAVITY_MPS2, RigidQuadrotorParams

# The scenario vehicle of the point-mass experiments ([vehicle] defaults of the schema).
VEHICLE = RigidQuadrotorParams.from_vehicle(mass_kg=5.0, thrust_coefficient=2.0e-4, drag_coefficient=3.0e-6,
                                            arm_length_m=0.25, max_rotor_speed_radps=1500.0)


def _rotorpy_params(name):
    pytest.importorskip("rotorpy")
    if name == "crazyflie":
        from rotorpy.vehicles.crazyflie_params import quad_params
    else:
        from rotorpy.vehicles.hummingbird_params import quad_params
    return quad_params


def _command_schedule(hover, t):
    """Piecewise-constant rotor speeds: hover, roll, pitch, yaw, then climb while rolling back."""
    step = 0.02 * hover
    if t < 0.5:
        return np.full(4, hover)
    if t < 1.0:
        return hover + step * np.array([1.0, -1.0, -1.0, 1.0])      # left rotors faster: roll right
    if t < 1.5:
        return hover + step * np.array([-1.0, -1.0, 1.0, 1.0])      # rear rotors faster: pitch down
    if t < 2.5:
        return hover + 2 * step * np.array([1.0, -1.0, 1.0, -1.0])  # yaw
    if t < 3.0:
        return 1.05 * hover + step * np.array([1.0, 1.0, -1.0, -1.0])
    return np.full(4, hover)


# --- (a) against RotorPy --------------------------------------------------------------------------
@pytest.mark.parametrize("name, wind", [("crazyflie", (0.0, 0.0, 0.0)), ("hummingbird", (2.0, -1.0, 0.5))])
def test_matches_rotorpy_multirotor(name, wind):
    """Same parameters, same rotor-speed commands for 3.5 s: positions, attitudes, rates agree.

    RotorPy's Multirotor runs with its default aerodynamics on (aero=True: rotor drag, induced
    inflow, translational lift, flapping, body drag), motor noise 0 (its parameter files' value),
    no ground, and a tight DOP853 tolerance so that it is the reference; we run our RK4 at 4 ms.
    """
    from rotorpy.vehicles.multirotor import Multirotor

    quad_params = _rotorpy_params(name)
    params = RigidQuadrotorParams.from_rotorpy(quad_params, name)
    hover = params.hover_rotor_speed_radps
    initial = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
               "wind": np.array(wind), "rotor_speeds": np.full(4, hover)}
    reference = Multirotor(quad_params, initial_state=copy.deepcopy(initial), aero=True, enable_ground=False,
                           integrator_kwargs={"method": "DOP853", "rtol": 1e-10, "atol": 1e-10})
    theirs = copy.deepcopy(initial)
    ours = QuadrotorState(0.0, np.zeros((1, 3)), np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]]),
                          np.zeros((1, 3)), np.full((1, 4), hover))
    dt, worst = 0.02, {"position": 0.0, "quaternion": 0.0, "body_rates": 0.0}
    for k in range(175):
        command = _command_schedule(hover, k * dt)
        theirs = reference.step(theirs, {"cmd_motor_speeds": command}, dt)
        ours = integrate(ours, command[None], params, dt, wind_velocity=np.array(wind), substeps=5)
        worst["position"] = max(worst["position"], np.abs(theirs["x"] - ours.position[0]).max())
        worst["quaternion"] = max(worst["quaternion"], min(np.abs(theirs["q"] - ours.quaternion[0]).max(),
                                                           np.abs(theirs["q"] + ours.quaternion[0]).max()))
        worst["body_rates"] = max(worst["body_rates"], np.abs(theirs["w"] - ours.body_rates[0]).max())
    assert np.abs(theirs["x"]).max() > 5.0 and np.abs(theirs["w"]).max() > 0.3  # it really flew
    assert worst["position"] < 5e-5, worst      # m, over up to ~35 m of travel
    assert worst["quaternion"] < 1e-5, worst    # per component
    assert worst["body_rates"] < 2e-4, worst    # rad/s, rates up to 14 rad/s


def test_from_rotorpy_reads_the_parameter_files():
    quad_params = _rotorpy_params("hummingbird")
    params = RigidQuadrotorParams.from_rotorpy(quad_params)
    assert params.mass_kg == quad_params["mass"] and params.thrust_coefficient == quad_params["k_eta"]
    assert params.inertia[2, 2] == quad_params["Izz"] and params.gravity_mps2 == 9.81
    assert np.allclose(params.rotor_positions[0], quad_params["rotor_pos"]["r1"])
    assert params.translational_lift_coefficient == quad_params["k_h"]
    assert params.body_drag_coefficients == (quad_params["c_Dx"], quad_params["c_Dy"], quad_params["c_Dz"])


# --- (b) hover ----------------------------------------------------------------------------------
@pytest.mark.parametrize("params", [VEHICLE, "crazyflie", "hummingbird"])
def test_hover_rotor_speed_and_a_hovering_vehicle_stays_put(params):
    if isinstance(params, str):
        params = RigidQuadrotorParams.from_rotorpy(_rotorpy_params(params))
    expected = math.sqrt(params.mass_kg * params.gravity_mps2 / (4 * params.thrust_coefficient))
    assert params.hover_rotor_speed_radps == pytest.approx(expected, rel=1e-12)
    quadrotor = Quadrotor(params)
    state = quadrotor.hover_state(np.array([[0.0, 0.0, 10.0], [5.0, -3.0, 2.0]]), yaw_rad=[0.0, 1.0])
    start = state.position.copy()
    for _ in range(50):  # 5 s
        state, achieved = quadrotor.step(state, np.zeros((2, 3)))
    assert np.abs(state.position - start).max() < 1e-9
    assert np.abs(state.rotor_speeds - expected).max() < 1e-6
    assert not achieved.saturated.any() and not achieved.cut.any()
    assert np.allclose(achieved.thrust, params.mass_kg * params.gravity_mps2, rtol=1e-9)


# --- (c) step size ------------------------------------------------------------------------------
def _aggressive_flight(params, integration_substeps):
    quadrotor = Quadrotor(params, integration_substeps=integration_substeps)
    state = quadrotor.hover_state(np.zeros((4, 3)), yaw_rad=[0.0, 1.0, 2.0, 3.0])
    rng = np.random.default_rng(0)
    for k in range(30):
        state, _ = quadrotor.step(state, rng.normal(0.0, 4.0, (4, 3)), yaw_rad=0.3 * k)
    return state


@pytest.mark.parametrize("params, tolerance_m", [(VEHICLE, 1e-4), ("hummingbird", 5e-3)])
def test_inner_step_against_a_ten_times_finer_step(params, tolerance_m):
    """Controller and mixer at 250 Hz; RK4 at 4 ms against 0.4 ms, 3 s of random 4 m/s² commands.

    Measured: scenario vehicle 2e-5 m, Hummingbird 1.2e-3 m (its mixer saturates at every yaw
    step, so the thrust switches within a step); the open-loop integrator alone: < 1e-5 m.
    """
    if isinstance(params, str):
        params = RigidQuadrotorParams.from_rotorpy(_rotorpy_params(params))
    coarse, fine = _aggressive_flight(params, 1), _aggressive_flight(params, 10)
    assert np.abs(fine.position).max() > 3.0
    assert np.abs(coarse.position - fine.position).max() < tolerance_m
    assert np.abs(coarse.quaternion - fine.quaternion).max() < 10 * tolerance_m
    hover = params.hover_rotor_speed_radps
    rng = np.random.default_rng(1)
    commands = hover * (1 + rng.normal(0, 0.03, (20, 1, 4)))
    open_loop = {}
    for substeps in (25, 250):
        state = QuadrotorState.hover(np.zeros((1, 3)), params)
        for command in commands:
            state = integrate(state, command, params, 0.1, substeps=substeps)
        open_loop[substeps] = state
    assert np.abs(open_loop[25].position - open_loop[250].position).max() < 1e-5
    assert np.abs(open_loop[25].body_rates - open_loop[250].body_rates).max() < 1e-5


def test_blocks_do_not_mix_drones():
    """70 drones (one full block of 64 and a partial one) fly exactly as each would alone."""
    quadrotor = Quadrotor(VEHICLE)
    rng = np.random.default_rng(3)
    state = quadrotor.hover_state(rng.normal(0, 10, (70, 3)), yaw_rad=rng.uniform(-3, 3, 70))
    commands = rng.normal(0, 5, (70, 3))
    together, achieved = quadrotor.step(state, commands)
    for k in (0, 63, 64, 69):
        alone_state = QuadrotorState(0.0, *(getattr(state, f)[k:k + 1] for f in (
            "position", "velocity", "quaternion", "body_rates", "rotor_speeds")))
        alone, alone_achieved = quadrotor.step(alone_state, commands[k:k + 1])
        assert np.array_equal(alone.position[0], together.position[k])
        assert np.array_equal(alone_achieved.accel[0], achieved.accel[k])


# --- (d) mixer ----------------------------------------------------------------------------------
def _wrench(rotor_speeds, params):
    return (params.allocation_matrix @ (params.thrust_coefficient * rotor_speeds.T ** 2)).T


def test_mixer_reproduces_a_feasible_wrench_exactly():
    wrench = np.array([[60.0, 0.5, -0.3, 0.05]])
    command, saturated = mix(wrench[:, 0], wrench[:, 1:], VEHICLE)
    assert not saturated[0]
    assert np.allclose(_wrench(command, VEHICLE), wrench, rtol=1e-9, atol=1e-12)


def test_mixer_gives_up_yaw_first_and_keeps_thrust_and_roll_pitch():
    thrust, roll, pitch = 2.0 * VEHICLE.mass_kg * GRAVITY_MPS2, 3.0, -2.0
    yaw = 50.0  # far beyond what k_m ω² can give at this thrust
    command, saturated = mix(np.array([thrust]), np.array([[roll, pitch, yaw]]), VEHICLE)
    achieved = _wrench(command, VEHICLE)[0]
    assert saturated[0]
    assert achieved[0] == pytest.approx(thrust, rel=1e-9)
    assert achieved[1] == pytest.approx(roll, rel=1e-9) and achieved[2] == pytest.approx(pitch, rel=1e-9)
    assert 0 < achieved[3] < yaw
    assert (command <= VEHICLE.max_rotor_speed_radps * (1 + 1e-12)).all() and (command >= 0).all()


def test_mixer_clips_at_the_rotor_limits():
    too_much = 4 * VEHICLE.thrust_coefficient * VEHICLE.max_rotor_speed_radps ** 2 * 1.5
    command, saturated = mix(np.array([too_much, -10.0]), np.zeros((2, 3)), VEHICLE)
    assert saturated.all()
    assert np.allclose(command[0], VEHICLE.max_rotor_speed_radps) and np.allclose(command[1], 0.0)


@pytest.mark.parametrize("airspeed_z", [-40.0, 0.0, 30.0, 120.0])
def test_mixer_inverts_each_rotors_thrust_with_its_inflow(airspeed_z):
    """Rotor thrust ``k_f ω² - k_z ω u_z`` (the model's) equals the allocated share of the wrench."""
    dragged = RigidQuadrotorParams.from_vehicle(5.0, 2.0e-4, 3.0e-6, 0.25, 1500.0, rotor_drag_rate_per_s=0.3)
    assert dragged.induced_inflow_coefficient > 0
    wrench = np.array([[60.0, 0.5, -0.3, 0.0]])
    command, saturated = mix(wrench[:, 0], wrench[:, 1:], dragged, airspeed_z=np.array([airspeed_z]))
    per_rotor = (dragged.thrust_coefficient * command ** 2
                 - dragged.induced_inflow_coefficient * airspeed_z * command)[0]
    assert not saturated[0]
    np.testing.assert_allclose(dragged.allocation_matrix[:3] @ per_rotor, wrench[0, :3], rtol=1e-9, atol=1e-9)
    # the rising branch: more speed, more thrust, so roll and pitch keep their sign
    assert (2 * dragged.thrust_coefficient * command[0] - dragged.induced_inflow_coefficient * airspeed_z > 0).all()


def test_fast_flight_with_rotor_drag_does_not_tumble():
    """At 200 m/s with the default rotor drag (0.3 /s) the inflow reverses ``dT/dω`` below
    ``ω* = k_z u_z / (2 k_f)``; a mixer inverting ``k_f ω²`` alone flipped the vehicle (166°)."""
    dragged = RigidQuadrotorParams.from_vehicle(5.0, 2.0e-4, 3.0e-6, 0.25, 1500.0, rotor_drag_rate_per_s=0.3)
    vehicle = Quadrotor(dragged, GeometricController.for_vehicle(dragged), control_period_s=0.05, inner_step_s=0.0025)
    state = vehicle.hover_state(np.zeros((1, 3)))
    state.velocity[:] = [200.0, 0.0, 0.0]
    worst = 0.0
    for _ in range(100):
        state, achieved = vehicle.step(state, np.array([[50.0, 0.0, 0.0]]), np.zeros(1), 0.05)
        worst = max(worst, math.degrees(achieved.tilt[0]))
    assert worst <= 46.0
    assert np.isfinite(state.position).all()


def test_saturation_acts_on_the_flight():
    """The same climb command with a lower rotor limit climbs less, and says so."""
    limited = RigidQuadrotorParams.from_vehicle(5.0, 2.0e-4, 3.0e-6, 0.25, 1.4 * VEHICLE.hover_rotor_speed_radps)
    results = {}
    for name, params in (("full", VEHICLE), ("limited", limited)):
        quadrotor = Quadrotor(params, GeometricController.for_vehicle(params, max_tilt_rad=math.radians(80)))
        state = quadrotor.hover_state(np.zeros((1, 3)))
        for _ in range(10):
            state, achieved = quadrotor.step(state, np.array([[0.0, 0.0, 15.0]]))
        results[name] = (state, achieved)
    full, limited_result = results["full"], results["limited"]
    assert full[1].accel[0, 2] == pytest.approx(15.0, abs=0.3) and not full[1].cut[0]
    # the limited vehicle gets at most 4 k_f ω_max² / m - g = 0.96 g
    ceiling = limited.max_specific_force_mps2 - GRAVITY_MPS2
    assert limited_result[1].accel[0, 2] <= ceiling + 1e-6 and limited_result[1].cut[0]
    assert limited_result[0].position[0, 2] < full[0].position[0, 2] - 2.0
    assert (limited_result[1].rotor_speeds <= limited.max_rotor_speed_radps + 1e-9).all()


# --- (e) thrust cone ----------------------------------------------------------------------------
_accel = st.lists(st.tuples(*[st.floats(-60, 60)] * 3), min_size=1, max_size=20)
_limits = st.tuples(st.floats(1.0, 89.0), st.floats(0.0, 8.0), st.floats(1.0, 80.0))


@settings(max_examples=150, deadline=None)
@given(_accel, _limits)
def test_thrust_cone_projection_properties(accel, limits):
    tilt_deg, min_force, extra = limits
    max_force = min_force + extra
    accel = np.array(accel, dtype=float)
    out, cut = project_to_thrust_cone(accel, math.radians(tilt_deg), min_force, max_force)
    force, force_in = out + [0, 0, GRAVITY_MPS2], accel + [0, 0, GRAVITY_MPS2]
    horizontal = np.hypot(force[:, 0], force[:, 1])
    slack = 1e-9 * (max_force + GRAVITY_MPS2)
    # vertical first: the vertical thrust is the command's, clipped
    assert np.allclose(force[:, 2], np.clip(force_in[:, 2], min_force, max_force), rtol=0, atol=slack)
    # inside the cone and the magnitude bounds
    assert (horizontal <= force[:, 2] * math.tan(math.radians(tilt_deg)) + slack).all()
    magnitude = np.linalg.norm(force, axis=1)
    assert (magnitude >= min_force - slack).all() and (magnitude <= max_force + slack).all()
    # the horizontal direction is kept
    cross = force[:, 0] * force_in[:, 1] - force[:, 1] * force_in[:, 0]
    assert np.allclose(cross, 0.0, atol=1e-9 * (1 + np.abs(force_in).max() ** 2))
    assert (force[:, 0] * force_in[:, 0] + force[:, 1] * force_in[:, 1] >= 0).all()
    # idempotent, and a command already inside comes back unchanged
    again, cut_again = project_to_thrust_cone(out, math.radians(tilt_deg), min_force, max_force)
    assert np.array_equal(again, out) and not cut_again.any()
    assert np.array_equal(out[~cut], accel[~cut])


# --- (f) tracking -------------------------------------------------------------------------------
@pytest.mark.parametrize("rotor_drag, tolerance", [(0.0, 1e-3), (None, 0.15)])
def test_controller_tracks_a_constant_acceleration(rotor_drag, tolerance):
    """After 1 s of settling the achieved mean acceleration is the command (drag compensated).

    With rotor drag the drag grows with the speed and the attitude loop lags it (desired body
    rates are taken as zero), which leaves ~5 % of the drag: 0.1 m/s² at 5 m/s here.
    """
    params = RigidQuadrotorParams.from_vehicle(5.0, 2.0e-4, 3.0e-6, 0.25, 1500.0, rotor_drag_coefficient=rotor_drag)
    quadrotor = Quadrotor(params)
    state = quadrotor.hover_state(np.zeros((2, 3)), yaw_rad=[0.0, 0.5])  # the second turns at 60 deg/s to 0
    command = np.array([[2.0, -1.0, 0.5], [-1.5, 1.0, -0.5]])
    errors = []
    for k in range(30):
        state, achieved = quadrotor.step(state, command, yaw_rad=0.0)
        if k >= 10:
            errors.append(np.abs(achieved.accel - command).max())
    assert max(errors) < tolerance
    assert np.abs(state.velocity).max() > 4.0


def test_attitude_control_at_hover_and_its_conventions():
    params = VEHICLE
    quaternion = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, math.sin(0.3), math.cos(0.3)]])
    thrust, torque, cut = attitude_control(np.zeros((2, 3)), [0.0, 0.6], quaternion, np.zeros((2, 3)), params,
                                           GeometricController.for_vehicle(params))
    assert np.allclose(thrust, params.mass_kg * GRAVITY_MPS2) and np.allclose(torque, 0.0, atol=1e-12)
    assert not cut.any()
    # a forward (east) command at yaw 0 pitches the nose down: positive torque about body y
    _, torque, _ = attitude_control(np.array([[3.0, 0.0, 0.0]]), 0.0, quaternion[:1], np.zeros((1, 3)), params,
                                    GeometricController.for_vehicle(params))
    assert torque[0, 1] > 0 and abs(torque[0, 0]) < 1e-12
    # quaternions are (x, y, z, w), body to world: yaw 0.6 rad turns body x toward world y
    rotation = rotation_matrices(quaternion)[1]
    assert np.allclose(rotation @ [1.0, 0.0, 0.0], [math.cos(0.6), math.sin(0.6), 0.0])


# --- (g) bad input ------------------------------------------------------------------------------
def _vehicle(**changes):
    values = dict(mass_kg=5.0, thrust_coefficient=2.0e-4, drag_coefficient=3.0e-6, arm_length_m=0.25,
                  max_rotor_speed_radps=1500.0)
    values.update(changes)
    return RigidQuadrotorParams.from_vehicle(**values)


@pytest.mark.parametrize("build, field", [
    (lambda: GeometricController.for_vehicle(VEHICLE, max_tilt_rad=0.0), "max_tilt_rad"),
    (lambda: GeometricController.for_vehicle(VEHICLE, max_tilt_rad=math.pi / 2), "max_tilt_rad"),
    (lambda: project_to_thrust_cone(np.zeros((1, 3)), math.radians(95), 0.0, 20.0), "max_tilt_rad"),
    (lambda: _vehicle(mass_kg=0.0), "mass_kg"),
    (lambda: _vehicle(mass_kg=-1.0), "mass_kg"),
    (lambda: _vehicle(inertia_kgm2=((0.0, 0, 0), (0, 0.1, 0), (0, 0, 0.1))), "inertia_kgm2"),
    (lambda: _vehicle(inertia_kgm2=((-0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1))), "inertia_kgm2"),
    (lambda: _vehicle(motor_time_constant_s=0.0), "motor_time_constant_s"),
    (lambda: _vehicle(motor_time_constant_s=-0.01), "motor_time_constant_s"),
    (lambda: _vehicle(max_rotor_speed_radps=200.0), "max_rotor_speed_radps"),   # hover is 248 rad/s
    (lambda: Quadrotor(VEHICLE, inner_step_s=0.003), "inner_step_s"),
    (lambda: Quadrotor(VEHICLE).step(Quadrotor(VEHICLE).hover_state(np.zeros((1, 3))), np.zeros((1, 3)), dt=0.01),
     "dt"),
    (lambda: Quadrotor(VEHICLE).step(Quadrotor(VEHICLE).hover_state(np.zeros((2, 3))),
                                     np.array([[0.0, 0, 0], [np.nan, 0, 0]])), "accel_command"),
])
def test_bad_input_is_one_line_naming_the_field(build, field):
    with pytest.raises(ValueError) as error:
        build()
    message = str(error.value)
    assert message.startswith(field + ":") and "\n" not in message


def test_one_thread_and_the_pool_fly_the_same_drones_bit_for_bit():
    """200 drones go through the single-thread kernel, 300 through the parallel one: the 200 shared
    drones end identical (each drone's flight depends on its own state only)."""
    rng = np.random.default_rng(3)
    vehicle = Quadrotor(VEHICLE, GeometricController.for_vehicle(VEHICLE), control_period_s=0.1)
    many = vehicle.hover_state(rng.normal(0.0, 50.0, (300, 3)))
    many.velocity[:] = rng.normal(0.0, 3.0, (300, 3))
    few = QuadrotorState(0.0, *(np.ascontiguousarray(a[:200]) for a in (many.position, many.velocity,
                                                                        many.quaternion, many.body_rates,
                                                                        many.rotor_speeds)))
    command = rng.normal(0.0, 4.0, (300, 3))
    flown_many, _ = vehicle.step(many, command, np.zeros(300), 0.1)
    flown_few, _ = vehicle.step(few, command[:200], np.zeros(200), 0.1)
    for name in ("position", "velocity", "quaternion", "body_rates", "rotor_speeds"):
        np.testing.assert_array_equal(getattr(flown_few, name), getattr(flown_many, name)[:200])
