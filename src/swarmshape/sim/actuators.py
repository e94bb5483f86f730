"""From a thrust vector to multirotor commands: collective thrust, attitude, rotor speeds.

Conventions: world frame x east, y north, z up; body z along the thrust; ZYX (yaw-pitch-roll)
Euler angles. The X-quadrotor has rotors at ±45° from body x at ``arm_length_m``; rotor ``k``
gives thrust ``k_f ω_k^2`` (N) and yaw torque ``± k_m ω_k^2`` (N·m), ω in rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmshape.model import GRAVITY_MPS2

__all__ = ["GRAVITY_MPS2", "QuadrotorParams", "thrust_vector", "attitude_from_thrust", "rotor_speeds",
           "actuator_commands", "ActuatorLog"]


@dataclass(frozen=True)
class QuadrotorParams:
    """Rotor model: thrust coefficient (N s^2), drag-torque coefficient (N m s^2), arm (m), ω limit (rad/s)."""

    thrust_coefficient: float = 2.0e-4
    drag_coefficient: float = 3.0e-6
    arm_length_m: float = 0.25
    max_rotor_speed_radps: float = 1500.0


def thrust_vector(accel: np.ndarray, mass_kg: float, gravity_compensation: bool) -> np.ndarray:
    """The paper's ``F = m a`` (N, 3), N, world frame; plus ``m g`` along z when compensating gravity."""
    force = mass_kg * accel
    if gravity_compensation:
        force = force.copy()
        force[:, 2] += mass_kg * GRAVITY_MPS2
    return force


def attitude_from_thrust(force: np.ndarray, yaw_rad):
    """Collective thrust (N,) in N and roll, pitch (N,) in rad that point body z along ``force``.

    ``yaw_rad`` is a scalar or (N,) array. A zero force keeps the attitude level.
    """
    thrust = np.linalg.norm(force, axis=1)
    b3 = np.where(thrust[:, None] > 1e-12, force / np.maximum(thrust, 1e-12)[:, None], [0.0, 0.0, 1.0])
    yaw = np.broadcast_to(np.asarray(yaw_rad, dtype=float), thrust.shape)
    heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    b2 = np.cross(b3, heading)
    b2 /= np.maximum(np.linalg.norm(b2, axis=1, keepdims=True), 1e-12)
    b1 = np.cross(b2, b3)
    # R = [b1 b2 b3]; roll = atan2(R32, R33), pitch = -asin(R31)
    roll = np.arctan2(b2[:, 2], b3[:, 2])
    pitch = -np.arcsin(np.clip(b1[:, 2], -1.0, 1.0))
    return thrust, roll, pitch


def rotor_speeds(thrust_n: np.ndarray, params: QuadrotorParams, torque_nm: np.ndarray | None = None):
    """Rotor speeds (N, 4), rad/s, of an X-quadrotor, and a (N,) bool flag where any rotor saturates.

    Solves the mixer ``[T, τx, τy, τz] = M · ω²`` for each drone; ``torque_nm`` (N, 3) defaults to
    zero (the point-mass model holds attitude). Rotor order: front-left, rear-left, rear-right,
    front-right; spin directions alternate. ω² below 0 is clipped to 0 and flagged.
    """
    n = thrust_n.shape[0]
    torque = np.zeros((n, 3)) if torque_nm is None else np.asarray(torque_nm, dtype=float)
    kf, km, arm = params.thrust_coefficient, params.drag_coefficient, params.arm_length_m / np.sqrt(2)
    mixer = np.array([
        [kf, kf, kf, kf],
        [kf * arm, kf * arm, -kf * arm, -kf * arm],    # roll: left rotors up
        [-kf * arm, kf * arm, kf * arm, -kf * arm],    # pitch: rear rotors up (nose down)
        [-km, km, -km, km],                            # yaw
    ])
    wrench = np.column_stack([thrust_n, torque])
    omega_squared = np.linalg.solve(mixer, wrench.T).T
    saturated = (omega_squared < 0).any(axis=1)
    omega = np.sqrt(np.clip(omega_squared, 0.0, None))
    saturated |= (omega > params.max_rotor_speed_radps).any(axis=1)
    return np.minimum(omega, params.max_rotor_speed_radps), saturated


def actuator_commands(accel: np.ndarray, mass_kg: float, yaw_rad, params: QuadrotorParams):
    """The whole chain for commanded accelerations ``accel`` (N, 3), m/s^2, world frame.

    A real multirotor holds itself up, so the thrust is always ``m (a + g ẑ)`` here, whatever
    the point-mass model's ``gravity_compensation`` says about the recorded thrust. Returns rotor
    speeds (N, 4) rad/s (capped at the limit), a (N,) saturation flag (a rotor would need a
    negative ω² or more than ``max_rotor_speed_radps``) and the tilt of the thrust axis from
    vertical (N,), rad.
    """
    force = thrust_vector(accel, mass_kg, gravity_compensation=True)
    thrust, roll, pitch = attitude_from_thrust(force, yaw_rad)
    omega, saturated = rotor_speeds(thrust, params)
    tilt = np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0))
    return omega, saturated, tilt


class ActuatorLog:
    """Running actuator figures of a run, updated at every control step for the flying drones.

    ``rotor_speed_max`` (N,) holds each drone's fastest rotor for the acceleration it flies (rad/s,
    NaN for drones not flying): what the history records. Saturation counts the drone-steps whose
    command asked for more than every rotor at its limit gives (or, with no thrust cone, whose
    rotors would pass the limit); cuts count the drone-steps whose command the thrust cone changed,
    with the largest and mean change ``|a_command - a_flown|`` (m/s²). A tilt above 90° (only
    without the cone) means a command that a multirotor can only fly inverted.
    """

    def __init__(self, n: int, mass_kg: float, params: QuadrotorParams):
        self.mass_kg, self.params = mass_kg, params
        self.rotor_speed_max = np.full(n, np.nan)
        self.drone_steps = 0
        self.saturated_steps = 0
        self.cut_steps = 0
        self.cut_total_mps2 = 0.0
        self.fastest = (0.0, float("nan"), -1)  # rad/s, s, drone
        self.steepest = (0.0, float("nan"), -1)  # rad, s, drone
        self.largest_cut = (0.0, None, -1)  # m/s², s (None: nothing cut), drone
        self.flown = False  # True once a rigid-body model reported what it flew (measured)

    def update(self, t: float, command: np.ndarray, achieved, yaw_rad: float, flying: np.ndarray, measured=None):
        """One control step: ``command`` (N, 3) m/s² as the law asked, ``achieved``
        (:class:`~swarmshape.sim.dynamics.point_mass.Achieved`) what flies, ``flying`` (N,) bool;
        ``measured`` the rotor speeds (N, 4) rad/s and tilt (N,) rad a rigid-body model really flew
        with (else they follow from ``achieved`` through the X-quadrotor's mixer)."""
        ids = np.nonzero(flying)[0]
        self.rotor_speed_max[:] = np.nan
        if ids.size == 0:
            return
        if measured is None:
            omega, saturated, tilt = actuator_commands(achieved.accel[ids], self.mass_kg, yaw_rad, self.params)
        else:
            omega, tilt = measured[0][ids], measured[1][ids]
            saturated = np.zeros(ids.size, dtype=bool)
            self.flown = True
        fastest = omega.max(axis=1)
        self.rotor_speed_max[ids] = fastest
        self.drone_steps += ids.size
        self.saturated_steps += int((saturated | achieved.thrust_limited[ids]).sum())
        cut = np.where(achieved.cut[ids], np.linalg.norm(command[ids] - achieved.accel[ids], axis=1), 0.0)
        self.cut_steps += int(achieved.cut[ids].sum())
        self.cut_total_mps2 += float(cut.sum())
        self.fastest = _larger(self.fastest, fastest, t, ids)
        self.steepest = _larger(self.steepest, tilt, t, ids)
        self.largest_cut = _larger(self.largest_cut, cut, t, ids)

    def report(self) -> dict:
        """The ``actuators`` section of ``summary.json``."""
        return {
            "max_rotor_speed_radps": self.fastest[0], "max_rotor_speed_at_s": self.fastest[1],
            "max_rotor_speed_drone": self.fastest[2],
            "rotor_speed_limit_radps": self.params.max_rotor_speed_radps,
            "saturated_fraction": self.saturated_steps / self.drone_steps if self.drone_steps else 0.0,
            "saturated_drone_steps": self.saturated_steps, "drone_steps": self.drone_steps,
            "max_tilt_deg": float(np.degrees(self.steepest[0])), "max_tilt_at_s": self.steepest[1],
            "max_tilt_drone": self.steepest[2],
            "cut_fraction": self.cut_steps / self.drone_steps if self.drone_steps else 0.0,
            "cut_drone_steps": self.cut_steps,
            "mean_cut_mps2": self.cut_total_mps2 / self.cut_steps if self.cut_steps else 0.0,
            "max_cut_mps2": self.largest_cut[0], "max_cut_at_s": self.largest_cut[1],
            "max_cut_drone": self.largest_cut[2],
            # "cone": the change is the cone's cut; "flown": a rigid body's |commanded - flown|, which
            # also holds its drag and its attitude and motor lag (the fraction still counts cone cuts)
            "cut_measures": "flown" if self.flown else "cone",
        }


def _larger(best: tuple, values: np.ndarray, t: float, ids: np.ndarray) -> tuple:
    """``(value, t, drone)``: the larger of ``best`` and the largest of ``values`` (for ``ids``) now."""
    k = int(np.argmax(values))
    return (float(values[k]), t, int(ids[k])) if values[k] > best[0] else best
