"""Point-mass dynamics of the whole swarm over ``(N, 3)`` arrays, and the thrust cone it flies within."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmshape.model import GRAVITY_MPS2
from swarmshape.sim.dynamics.attitude_control import project_to_thrust_cone

__all__ = ["SwarmState", "step", "validate_state", "ThrustCone", "Achieved", "achieved_acceleration"]


def validate_state(position, velocity=None, *, names=("position", "velocity")):
    """Raise a one-line ``ValueError`` naming the first drone with a non-finite or mis-shaped state.

    ``position``, ``velocity`` : (N, 3) — m, m/s. Returns them as float arrays.
    """
    arrays = []
    for name, value in zip(names, (position, velocity)):
        if value is None:
            continue
        array = np.asarray(value, dtype=float)
        if array.ndim != 2 or array.shape[1] != 3:
            raise ValueError(f"{name}: expected shape (N, 3), got {array.shape}")
        finite = np.isfinite(array).all(axis=1)
        if not finite.all():
            k = int(np.argmin(finite))
            raise ValueError(f"{name}: drone {k} has a non-finite value {array[k].tolist()}")
        arrays.append(array)
    if len(arrays) == 2 and arrays[0].shape != arrays[1].shape:
        raise ValueError(f"velocity: shape {arrays[1].shape} does not match position {arrays[0].shape}")
    return tuple(arrays)


@dataclass(frozen=True, eq=False)
class SwarmState:
    """The swarm at one instant.

    t : float — s;  position : (N, 3) — m, world (x east, y north, z up);  velocity : (N, 3) — m/s
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray


def step(state: SwarmState, accel: np.ndarray, dt: float, max_speed_mps: float = np.inf, *,
         check: bool = True) -> SwarmState:
    """Advance by ``dt`` s under a constant acceleration ``accel`` (N, 3), m/s^2 (zero-order hold).

    Exact for a constant acceleration: ``p += v dt + a dt^2 / 2``, ``v += a dt``; speeds above
    ``max_speed_mps`` are then scaled back to the limit (direction kept). With ``check`` (the
    default) a non-finite state or acceleration, or ``dt <= 0``, raises ``ValueError`` naming the
    drone; the simulation loop, which checks its state itself, passes ``check=False``.
    """
    if check:
        validate_state(state.position, state.velocity)
        (accel_checked,) = validate_state(accel, names=("accel",))
        if accel_checked.shape != np.shape(state.position):
            raise ValueError(f"accel: shape {accel_checked.shape} does not match position {np.shape(state.position)}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: must be a positive finite number of seconds, got {dt!r}")
    position = state.position + state.velocity * dt + 0.5 * accel * dt * dt
    velocity = state.velocity + accel * dt
    if np.isfinite(max_speed_mps):
        speed = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity = velocity * np.minimum(1.0, max_speed_mps / np.maximum(speed, 1e-12))
    return SwarmState(state.t + dt, position, velocity)


@dataclass(frozen=True)
class ThrustCone:
    """What a thrust-only vehicle can fly: the specific force ``f = a + g ẑ`` (m/s², world) within
    ``max_tilt_rad`` of +z, ``f_z >= min_specific_force_mps2`` (idling rotors) and
    ``|f| <= max_specific_force_mps2 = 4·k_f·ω_max²/m`` (every rotor at its limit)."""

    max_tilt_rad: float
    min_specific_force_mps2: float
    max_specific_force_mps2: float

    @classmethod
    def from_vehicle(cls, vehicle) -> "ThrustCone":
        """From a scenario's ``[vehicle]`` table (tilt in degrees, rotor constants)."""
        most = 4 * vehicle.thrust_coefficient * vehicle.max_rotor_speed_radps ** 2 / vehicle.mass_kg
        return cls(math.radians(vehicle.max_tilt_deg), vehicle.min_specific_thrust_mps2, most)

    def reachable_mps2(self) -> dict:
        """The largest accelerations (m/s²) the cone allows from hover: sideways, up, down."""
        sideways = min(GRAVITY_MPS2 * math.tan(self.max_tilt_rad),
                       math.sqrt(max(self.max_specific_force_mps2 ** 2 - GRAVITY_MPS2 ** 2, 0.0)))
        return {"sideways": sideways, "up": self.max_specific_force_mps2 - GRAVITY_MPS2,
                "down": GRAVITY_MPS2 - self.min_specific_force_mps2}


@dataclass(frozen=True, eq=False)
class Achieved:
    """What flew for a command: ``accel`` (N, 3) m/s², world; ``cut`` (N,) bool where the cone
    changed the command; ``thrust_limited`` (N,) bool where it asked for more than every rotor at
    its limit gives (rotor saturation)."""

    accel: np.ndarray
    cut: np.ndarray
    thrust_limited: np.ndarray


def achieved_acceleration(command: np.ndarray, cone: ThrustCone | None, flown: np.ndarray) -> Achieved:
    """The accelerations (N, 3), m/s², world, that the drones ``flown`` (N,) bool fly for the
    commanded ``command`` (N, 3): projected into ``cone`` (vertical part first, then horizontal
    within the tilt; :func:`~swarmshape.sim.dynamics.attitude_control.project_to_thrust_cone`).
    Drones not flown keep their command; ``cone = None`` is the paper's unconstrained point mass."""
    n = command.shape[0]
    none = np.zeros(n, dtype=bool)
    if cone is None or not flown.any():
        return Achieved(command, none, none)
    ids = np.nonzero(flown)[0]
    projected, cut = project_to_thrust_cone(command[ids], cone.max_tilt_rad, cone.min_specific_force_mps2,
                                            cone.max_specific_force_mps2, GRAVITY_MPS2)
    accel = command.copy()
    accel[ids] = projected
    cut_all, limited = none.copy(), none.copy()
    cut_all[ids] = cut
    specific = command[ids] + [0.0, 0.0, GRAVITY_MPS2]
    limited[ids] = np.einsum("ij,ij->i", specific, specific) > cone.max_specific_force_mps2 ** 2
    return Achieved(accel, cut_all, limited)
