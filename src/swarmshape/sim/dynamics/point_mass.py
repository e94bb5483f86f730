"""Point-mass dynamics of the whole swarm over ``(N, 3)`` arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SwarmState", "step", "validate_state"]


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
