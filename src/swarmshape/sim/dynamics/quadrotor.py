"""Rigid-body quadrotor swarm: state of arrays, numba RK4 kernels, and the closed-loop vehicle model.

State per drone (struct of arrays, row ``i`` is drone ``i``):

* ``position`` (N, 3), m, world frame (x east, y north, z up);
* ``velocity`` (N, 3), m/s, world frame;
* ``quaternion`` (N, 4), ``(x, y, z, w)`` — scalar last, as RotorPy and SciPy — rotating body
  vectors into the world frame;
* ``body_rates`` (N, 3), rad/s, body frame (x forward, y left, z up);
* ``rotor_speeds`` (N, 4), rad/s, rotor order of :mod:`~swarmshape.sim.dynamics.quadrotor_params`.

Forces: rotor thrust along body z, rotor drag, translational lift, body drag (all at the air
velocity ``v - wind``), gravity along -z; torques from the rotor thrusts and drags at their hubs,
the rotors' yaw reaction ``±k_m ω²``, flapping, and the full inertia in Euler's equation. The
rotor speeds follow their command with a first-order lag.

Integrator: classical fourth-order Runge–Kutta on position, velocity, quaternion and body rates,
with the rotor speeds taken from the exact solution of the motor lag under the held command
(``ω(t) = c + (ω₀ - c) e^{-t/τ}``, so the motor adds no stiffness); the quaternion is
renormalised after each step. :class:`Quadrotor` runs the controller and mixer at a fixed inner
rate (default 250 Hz, 4 ms; their outputs held over the step, as on a flight controller) and one
RK4 step per inner step (``integration_substeps`` more, for the accuracy check against a 10x
finer step) within each control period.

Speed (the kernels are in :mod:`~swarmshape.sim.dynamics.rigid_body`): the swarm is cut into blocks of
``LANES`` drones, ``prange`` over blocks; inside a block
each quantity is a row of ``LANES`` values, so each per-drone loop compiles to AVX2 instructions
(no Python error checks, parameters passed as tuples: nothing in the loops stops LLVM).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmshape.sim.dynamics.attitude_control import GeometricController
from swarmshape.sim.dynamics.quadrotor_params import RigidQuadrotorParams
from swarmshape.sim.dynamics.rigid_body import LANES, fly_block, fly_kernel, fly_serial, integrate_block, integrate_kernel

__all__ = ["QuadrotorState", "QuadrotorAchieved", "Quadrotor", "integrate", "DEFAULT_INNER_STEP_S"]

#: Inner step of controller, mixer and integrator, s (250 Hz). See the module docstring.
DEFAULT_INNER_STEP_S = 0.004
#: Up to this many drones one thread flies them all: a few blocks gain little from a second core and
#: lose up to 100x when it is busy (measured at 120 drones: 0.12 ms a step on one thread, 3-11 ms on two).
SERIAL_DRONES = 256


# --- state, results, vehicle -----------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class QuadrotorState:
    """The swarm of quadrotors at one instant (arrays as in the module docstring); ``t`` in s."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    rotor_speeds: np.ndarray

    @classmethod
    def hover(cls, position, params: RigidQuadrotorParams, yaw_rad=0.0, t: float = 0.0) -> "QuadrotorState":
        """Drones at rest at ``position`` (N, 3), level, heading ``yaw_rad`` (scalar or (N,)), rotors at hover."""
        position = _array("position", position, width=3).copy()
        n = position.shape[0]
        half_yaw = 0.5 * np.broadcast_to(np.asarray(yaw_rad, dtype=float), (n,))
        quaternion = np.zeros((n, 4))
        quaternion[:, 2], quaternion[:, 3] = np.sin(half_yaw), np.cos(half_yaw)
        return cls(t, position, np.zeros((n, 3)), quaternion, np.zeros((n, 3)),
                   np.full((n, 4), params.hover_rotor_speed_radps))

    def copy(self) -> "QuadrotorState":
        return QuadrotorState(self.t, *(np.array(a, dtype=np.float64, order="C") for a in (
            self.position, self.velocity, self.quaternion, self.body_rates, self.rotor_speeds)))


@dataclass(frozen=True, eq=False)
class QuadrotorAchieved:
    """What really flew during one control step, per drone (the point mass's ``Achieved`` and more).

    accel : (N, 3) — m/s², world; the mean over the step, ``(v_end - v_start) / dt``.
    cut : (N,) bool — the thrust cone shortened the command at some inner step.
    saturated : (N,) bool — the mixer clipped a rotor or gave up torque at some inner step.
    thrust : (N,) — N; rotor thrust ``k_f Σ ω²`` at the end of the step.
    tilt : (N,) — rad; angle of body z from world z at the end of the step.
    rotor_speeds : (N, 4) — rad/s at the end of the step.
    """

    accel: np.ndarray
    cut: np.ndarray
    saturated: np.ndarray
    thrust: np.ndarray
    tilt: np.ndarray
    rotor_speeds: np.ndarray

    @property
    def thrust_limited(self) -> np.ndarray:
        """(N,) bool: the rotors' limits bound what flew (the mixer saturated), as the point mass names it."""
        return self.saturated


def _array(name, value, n=None, width=3):
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != width or (n is not None and array.shape[0] != n):
        raise ValueError(f"{name}: expected shape ({'N' if n is None else n}, {width}), got {array.shape}")
    return array


def _wind(wind_velocity, n):
    if wind_velocity is None:
        return np.zeros((n, 3))
    wind = np.asarray(wind_velocity, dtype=np.float64)
    if wind.shape == (3,):
        return np.ascontiguousarray(np.broadcast_to(wind, (n, 3)))
    return _array("wind_velocity", wind, n)


def _substeps(duration_s: float, step_s: float, name: str) -> int:
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"{name}: must be a positive finite number of seconds, got {duration_s!r}")
    count = round(duration_s / step_s)
    if count < 1 or abs(count * step_s - duration_s) > 1e-9 * duration_s:
        raise ValueError(f"{name}: the inner step {step_s!r} s does not divide {duration_s!r} s")
    return count


def integrate(state: QuadrotorState, rotor_speed_command, params: RigidQuadrotorParams, dt: float,
              wind_velocity=None, substeps: int = 1) -> QuadrotorState:
    """Advance the swarm ``dt`` s under rotor-speed commands (N, 4), rad/s, held (zero-order hold).

    Commands are clipped to the rotor limits (what the motors can follow); ``substeps`` RK4 steps
    of ``dt / substeps`` each; ``wind_velocity`` (3,) or (N, 3) m/s world, default still air.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: must be a positive finite number of seconds, got {dt!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps: must be a positive integer, got {substeps!r}")
    new = state.copy()
    n = new.position.shape[0]
    command = _array("rotor_speed_command", rotor_speed_command, n, 4)
    arguments = (new.position, new.velocity, new.quaternion, new.body_rates, new.rotor_speeds, command,
                 _wind(wind_velocity, n), params.packed(), dt / substeps, int(substeps))
    if n <= LANES:  # one block: no thread pool to wake
        integrate_block(0, n, *arguments)
    else:
        integrate_kernel(*arguments)
    return QuadrotorState(state.t + dt, new.position, new.velocity, new.quaternion, new.body_rates, new.rotor_speeds)


class Quadrotor:
    """The rigid-body quadrotor vehicle model: acceleration commands in, what flew out.

    Parameters
    ----------
    params : RigidQuadrotorParams
    controller : GeometricController, optional — default ``GeometricController.for_vehicle(params)``.
    control_period_s : float — the formation law's period, s; a whole number of inner steps.
    inner_step_s : float — period of the controller and mixer (zero-order hold), s; default 4 ms (250 Hz).
    integration_substeps : int — RK4 steps per inner step (default 1; 10 for the accuracy check).
    """

    def __init__(self, params: RigidQuadrotorParams, controller: GeometricController | None = None,
                 control_period_s: float = 0.1, inner_step_s: float = DEFAULT_INNER_STEP_S,
                 integration_substeps: int = 1):
        if not isinstance(params, RigidQuadrotorParams):
            raise ValueError(f"params: expected RigidQuadrotorParams, got {type(params).__name__}")
        if not (math.isfinite(inner_step_s) and inner_step_s > 0):
            raise ValueError(f"inner_step_s: must be a positive finite number of seconds, got {inner_step_s!r}")
        if not (math.isfinite(control_period_s) and control_period_s > 0):
            raise ValueError(f"control_period_s: must be a positive finite number of seconds, got {control_period_s!r}")
        if int(integration_substeps) != integration_substeps or integration_substeps < 1:
            raise ValueError(f"integration_substeps: must be a positive integer, got {integration_substeps!r}")
        self.params = params
        self.controller = controller if controller is not None else GeometricController.for_vehicle(params)
        self.inner_step_s = float(inner_step_s)
        self.integration_substeps = int(integration_substeps)
        self.steps_per_period = _substeps(control_period_s, self.inner_step_s, "inner_step_s")
        self.control_period_s = float(control_period_s)
        self._packed = params.packed()
        self._gains = self.controller.packed(params)

    def hover_state(self, position, yaw_rad=0.0, t: float = 0.0) -> QuadrotorState:
        """Drones at rest at ``position`` (N, 3), level, rotors at the hover speed."""
        return QuadrotorState.hover(position, self.params, yaw_rad, t)

    def step(self, state: QuadrotorState, accel_command, yaw_rad=None, dt: float | None = None,
             wind_velocity=None) -> tuple[QuadrotorState, QuadrotorAchieved]:
        """Fly ``dt`` s (default the control period) under a held acceleration command.

        Parameters
        ----------
        state : QuadrotorState
        accel_command : (N, 3) array — m/s², world; gravity not included (hover is 0).
        yaw_rad : float or (N,) array, optional — desired heading of body x from world x (east),
            counter-clockwise; default: each drone keeps its heading at the start of the step.
        dt : float, optional — a whole number of inner steps; default the control period.
        wind_velocity : (3,) or (N, 3) array, optional — m/s, world; default still air.

        Returns
        -------
        (QuadrotorState, QuadrotorAchieved)
        """
        steps = self.steps_per_period if dt is None else _substeps(dt, self.inner_step_s, "dt")
        new = state.copy()
        n = new.position.shape[0]
        accel = _array("accel_command", accel_command, n)
        finite = np.isfinite(accel).all(axis=1)
        if not finite.all():
            k = int(np.argmin(finite))
            raise ValueError(f"accel_command: drone {k} has a non-finite value {accel[k].tolist()}")
        if yaw_rad is None:
            qx, qy, qz, qw = new.quaternion.T
            yaw_rad = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        yaw = np.ascontiguousarray(np.broadcast_to(np.asarray(yaw_rad, dtype=np.float64), (n,)))
        achieved_accel, thrust, tilt = np.empty((n, 3)), np.empty(n), np.empty(n)
        cut, saturated = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        arguments = (new.position, new.velocity, new.quaternion, new.body_rates, new.rotor_speeds, accel, yaw,
                     _wind(wind_velocity, n), self._packed, self._gains, self.inner_step_s, steps,
                     self.integration_substeps, achieved_accel, cut, thrust, tilt, saturated)
        if n <= LANES:  # one block: no thread pool to wake
            fly_block(0, n, *arguments)
        elif n <= SERIAL_DRONES:
            fly_serial(*arguments)
        else:
            fly_kernel(*arguments)
        new_state = QuadrotorState(state.t + steps * self.inner_step_s, new.position, new.velocity,
                                   new.quaternion, new.body_rates, new.rotor_speeds)
        return new_state, QuadrotorAchieved(achieved_accel, cut, saturated, thrust, tilt, new.rotor_speeds.copy())
