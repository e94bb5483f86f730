"""The simulation's assignment policy: hysteresis in metres for every objective."""

import numpy as np
import pytest

from swarmshape.sim.matching_policy import MatchingPolicy, distance_norm
from swarmshape.model.schema import AssignmentConfig

SLOTS = np.array([[1.0, 0, 0], [9.0, 0, 0]])
# first the drones sit at 9 m and 1 m (drone 0 -> slot 1); then they move to 0 m and 10 m, where
# the held matching costs 9 m + 9 m and the swapped one 1 m + 1 m
BEFORE = np.array([[9.0, 0, 0], [1.0, 0, 0]])
AFTER = np.array([[0.0, 0, 0], [10.0, 0, 0]])


def held_after_move(objective, hysteresis_m):
    assigner = MatchingPolicy(AssignmentConfig(objective=objective, hysteresis_m=hysteresis_m), 2)
    followers = np.arange(2)
    assert assigner.update(0.0, "k", followers, BEFORE, SLOTS).tolist() == [1, 0]
    return assigner.update(0.1, "k", followers, AFTER, SLOTS).tolist() == [1, 0]


@pytest.mark.parametrize("objective,gain_m", [
    ("sum", 16.0),                                   # 18 m -> 2 m total
    ("sum_squared", np.sqrt(162.0) - np.sqrt(2.0)),  # 12.73 m -> 1.41 m root-sum-square (not 160 m^2)
    ("bottleneck", 8.0),                             # 9 m -> 1 m longest (not a total against a max)
])
def test_hysteresis_compares_metres_of_the_objectives_own_norm(objective, gain_m):
    held = np.array([1, 0])
    best = np.array([0, 1])
    assert distance_norm(AFTER, SLOTS, held, objective) - distance_norm(AFTER, SLOTS, best, objective) \
        == pytest.approx(gain_m)
    assert held_after_move(objective, gain_m + 0.5)      # gain below the hysteresis: keep the slots
    assert not held_after_move(objective, gain_m - 0.5)  # gain above it: switch
    assert not held_after_move(objective, 0.0)
