"""Point-mass dynamics of the whole swarm over ``(N, 3)`` arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SwarmState", "step"]


@dataclass(frozen=True, eq=False)
class SwarmState:
    """The swarm at one instant.

    t : float — s;  position : (N, 3) — m, world (x east, y north, z up);  velocity : (N, 3) — m/s
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray


def step(state: SwarmState, accel: np.ndarray, dt: float, max_speed_mps: float = np.inf) -> SwarmState:
    """Advance by ``dt`` s under a constant acceleration ``accel`` (N, 3), m/s^2 (zero-order hold).

    Exact for a constant acceleration: ``p += v dt + a dt^2 / 2``, ``v += a dt``; speeds above
    ``max_speed_mps`` are then scaled back to the limit (direction kept).
    """
    position = state.position + state.velocity * dt + 0.5 * accel * dt * dt
    velocity = state.velocity + accel * dt
    if np.isfinite(max_speed_mps):
        speed = np.linalg.norm(velocity, axis=1, keepdims=True)
        velocity = velocity * np.minimum(1.0, max_speed_mps / np.maximum(speed, 1e-12))
    return SwarmState(state.t + dt, position, velocity)
