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


def test_the_first_solve_after_a_plan_starts_from_the_plans_matching(monkeypatch):
    """After :meth:`adopt` the next solve of that problem was cold (2.4 s at 16,000 drones); it now
    starts from the adopted matching, then warm-starts as before, and a new problem is cold."""
    import swarmshape.sim.matching_policy as policy_module

    calls = []
    real = policy_module.assign

    def recording(*args, **kwargs):
        calls.append({k: kwargs.get(k) for k in ("warm_start", "initial_matching")})
        return real(*args, **kwargs)

    monkeypatch.setattr(policy_module, "assign", recording)
    rng = np.random.default_rng(4)
    slots = rng.normal(0.0, 20.0, (30, 3))
    planned = rng.permutation(30)  # any matching: the solve must still be exact
    policy = MatchingPolicy(AssignmentConfig(objective="sum"), 31)
    followers = np.arange(1, 31)
    policy.adopt(0.0, ("v", 30), followers, planned)
    positions = slots[planned] + rng.normal(0.0, 3.0, (30, 3))
    kept = policy.update(0.1, ("v", 30), followers, positions, slots)
    assert calls[0]["initial_matching"].tolist() == planned.tolist() and calls[0]["warm_start"] is None
    assert kept.tolist() == real(positions, slots).slot_of.tolist()
    policy.update(0.2, ("v", 30), followers, positions, slots)
    assert calls[1]["warm_start"] is not None and calls[1]["initial_matching"] is None
    policy.update(0.3, ("circle", 30), followers, positions, slots)
    assert calls[2] == {"warm_start": None, "initial_matching": None}
