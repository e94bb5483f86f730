"""Faults and disturbances: drone losses and where lost drones fall, the followers' link to the leader, wind.

Every random draw here comes from the generator handed in (the simulation derives it from the
scenario's seed, separately from the initial cloud's), so a scenario stays reproducible bit for
bit and turning a fault off leaves every other draw unchanged.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from swarmshape.model import GRAVITY_MPS2

__all__ = ["LeaderLink", "Wind", "random_losses", "promote_follower", "ground_height", "fall"]


class LeaderLink:
    """What the followers know of the leader: packets delayed by ``delay_s``, lost with a probability.

    The leader broadcasts ``(t, position, velocity, acceleration)`` every control step; the
    followers keep the newest packet that has arrived and extrapolate it at constant velocity:
    ``p + v (t - t_packet)``. With no delay and no loss the estimate is the leader's state exactly.
    """

    def __init__(self, delay_s: float, loss_probability: float, rng: np.random.Generator,
                 position, velocity, accel):
        self.delay_s, self.loss_probability, self.rng = delay_s, loss_probability, rng
        self.in_flight: deque = deque()
        self.heard = (0.0, np.array(position, float), np.array(velocity, float), np.array(accel, float))

    def send(self, t: float, position, velocity, accel):
        if self.loss_probability > 0 and self.rng.random() < self.loss_probability:
            return
        self.in_flight.append((t + self.delay_s, t, position.copy(), velocity.copy(), accel.copy()))

    def estimate(self, t: float):
        """Estimated leader position (m), velocity (m/s), acceleration (m/s^2) at ``t``, and the age (s)."""
        while self.in_flight and self.in_flight[0][0] <= t + 1e-9:
            _, stamp, position, velocity, accel = self.in_flight.popleft()
            self.heard = (stamp, position, velocity, accel)
        stamp, position, velocity, accel = self.heard
        age = t - stamp
        if age == 0.0:
            return position, velocity, accel, 0.0
        return position + velocity * age, velocity, accel, age


class Wind:
    """A disturbance acceleration (m/s^2, world frame): a constant part plus gusts.

    Gusts are an Ornstein–Uhlenbeck process per drone with standard deviation ``gust_mps2`` and
    correlation time ``gust_time_s``, advanced exactly over each step.
    """

    def __init__(self, constant_mps2, gust_mps2: float, gust_time_s: float, n: int, rng: np.random.Generator):
        self.constant = np.asarray(constant_mps2, dtype=float)
        self.gust_mps2, self.gust_time_s, self.rng = gust_mps2, gust_time_s, rng
        self.gust = np.zeros((n, 3))
        self.active = bool(np.any(self.constant != 0) or gust_mps2 > 0)

    def step(self, dt: float) -> np.ndarray:
        if self.gust_mps2 > 0:
            decay = np.exp(-dt / self.gust_time_s)
            self.gust = decay * self.gust + self.gust_mps2 * np.sqrt(1 - decay**2) * self.rng.standard_normal(self.gust.shape)
        return self.constant + self.gust


def random_losses(rate_per_s: float, dt: float, candidates: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Drones among ``candidates`` lost during one step of ``dt`` s at ``rate_per_s`` each (Poisson)."""
    if rate_per_s <= 0 or candidates.size == 0:
        return np.empty(0, dtype=np.int64)
    lost = rng.random(candidates.size) < -np.expm1(-rate_per_s * dt)
    return candidates[lost]


def promote_follower(position, followers: np.ndarray, leader_position) -> int:
    """The documented failover rule: the follower closest to the lost leader's last position."""
    gaps = np.linalg.norm(position[followers] - leader_position, axis=1)
    return int(followers[int(np.argmin(gaps))])


def ground_height(scenario) -> float:
    """The ground, m (world z), where lost drones come to rest: ``world.ground_z_m`` as the
    scenario states it; unset, z = 0, or the lower of the leader's start and target when one is
    below 0 (so a scenario flown below z = 0 still has its ground under the leader)."""
    if scenario.world.ground_z_m is not None:
        return float(scenario.world.ground_z_m)
    return min(0.0, float(scenario.leader.start_m[2]), float(scenario.leader.target_m[2]))


def fall(position, velocity, dt: float, ground_z_m: float):
    """How lost drones (L, 3 positions m and velocities m/s, world) move over one step of ``dt`` s.

    Returns ``(accel, rest_z)``: the constant acceleration (L, 3) m/s² each flies over the step,
    and ``rest_z`` (L,) m, the height it rests at from the step's end (velocity 0 from then on; NaN
    while it still falls). A lost drone falls freely (g, no drag) until the step in which it would
    reach the ground: over that step it flies the one constant acceleration that puts it on the
    ground at the step's end, and there it stays. So its path stays one quadratic per step, which
    the continuous separation check follows exactly, and it touches down at most one step late
    (meanwhile at most ``|v_z| dt / 4`` below the ground: 0.6 m at 240 m/s and dt = 10 ms). A drone
    at or below the ground (lost there) stops where it is.
    """
    z, vz = position[:, 2], velocity[:, 2]
    accel = np.zeros_like(position)
    accel[:, 2] = -GRAVITY_MPS2
    down = z <= ground_z_m
    landing = ~down & (z + vz * dt - 0.5 * GRAVITY_MPS2 * dt * dt <= ground_z_m)
    accel[landing, 2] = 2 * (ground_z_m - z[landing] - vz[landing] * dt) / (dt * dt)
    accel[down] = -2 * velocity[down] / dt  # back where it was at the step's end: it stops there
    rest_z = np.full(z.shape, np.nan)
    rest_z[landing], rest_z[down] = ground_z_m, z[down]
    return accel, rest_z
