"""Leader guidance: from a start position and velocity to a target position and velocity.

The leader follows a cubic Hermite curve ``p(t)``, ``0 <= t <= T``, that matches both end
positions and velocities, then keeps the target velocity. A cubic's acceleration is linear in
time, so its largest magnitude is at one of the two ends:

    a(0) = (6 (p1 - p0) - T (4 v0 + 2 v1)) / T^2,   a(T) = (-6 (p1 - p0) + T (2 v0 + 4 v1)) / T^2.

With ``arrival_s`` left out, ``T`` is the shortest arrival time (to 1 ms) whose peak acceleration
stays within the leader's limit, found on a fine grid and refined by bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LeaderPlan", "plan_leader", "peak_acceleration"]


@dataclass(frozen=True)
class LeaderPlan:
    """A leader trajectory.

    Attributes
    ----------
    start_position, start_velocity, target_position, target_velocity : (3,) ndarray — m, m/s, world
    arrival_s : float — s, when the target is reached
    """

    start_position: np.ndarray
    start_velocity: np.ndarray
    target_position: np.ndarray
    target_velocity: np.ndarray
    arrival_s: float

    def state(self, t: float):
        """Position (m), velocity (m/s) and acceleration (m/s^2), each (3,), world frame, at ``t`` s."""
        T = self.arrival_s
        if t >= T:
            return self.target_position + self.target_velocity * (t - T), self.target_velocity.copy(), np.zeros(3)
        s = max(t, 0.0) / T
        p0, v0, p1, v1 = self.start_position, self.start_velocity, self.target_position, self.target_velocity
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        position = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        velocity = (d00 * p0 + d01 * p1) / T + d10 * v0 + d11 * v1
        acceleration = ((12 * s - 6) * p0 + (6 - 12 * s) * p1) / T**2 + ((6 * s - 4) * v0 + (6 * s - 2) * v1) / T
        return position, velocity, acceleration


def peak_acceleration(p0, v0, p1, v1, arrival_s: float) -> float:
    """Largest |a| (m/s^2) of the cubic from (p0, v0) to (p1, v1) in ``arrival_s`` seconds."""
    T = arrival_s
    gap = np.asarray(p1, float) - np.asarray(p0, float)
    v0, v1 = np.asarray(v0, float), np.asarray(v1, float)
    start = (6 * gap - T * (4 * v0 + 2 * v1)) / T**2
    end = (-6 * gap + T * (2 * v0 + 4 * v1)) / T**2
    return float(max(np.linalg.norm(start), np.linalg.norm(end)))


def plan_leader(start_position, start_velocity, target_position, target_velocity, *,
                max_accel_mps2: float, arrival_s: float | None = None) -> LeaderPlan:
    """Plan the leader's flight within ``max_accel_mps2``.

    Raises
    ------
    ValueError
        When ``arrival_s`` is given but needs more than the acceleration limit, or no arrival
        time up to 10^5 s respects it.
    """
    p0, v0, p1, v1 = (np.asarray(x, dtype=float) for x in (start_position, start_velocity, target_position, target_velocity))
    if arrival_s is not None:
        needed = peak_acceleration(p0, v0, p1, v1, arrival_s)
        if needed > max_accel_mps2 * (1 + 1e-9):
            raise ValueError(f"leader.arrival_s: {arrival_s} s needs a peak acceleration of {needed:.3g} m/s^2, "
                             f"above leader.max_accel_mps2 = {max_accel_mps2}")
        return LeaderPlan(p0, v0, p1, v1, float(arrival_s))
    return LeaderPlan(p0, v0, p1, v1, _shortest_arrival(p0, v0, p1, v1, max_accel_mps2))


def _shortest_arrival(p0, v0, p1, v1, max_accel):
    feasible = lambda T: peak_acceleration(p0, v0, p1, v1, T) <= max_accel  # noqa: E731
    grid = np.geomspace(1e-2, 1e5, 4000)
    ok = [T for T in grid if feasible(T)]
    if not ok:
        raise ValueError(f"leader.max_accel_mps2: {max_accel} m/s^2 is too low to reach the target "
                         "within 10^5 s")
    hi = ok[0]
    index = int(np.searchsorted(grid, hi))
    lo = grid[index - 1] if index > 0 else hi / 2
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return float(math.ceil(hi * 1000) / 1000) if feasible(math.ceil(hi * 1000) / 1000) else float(hi)
