"""The safety filter's pair search (swarmshape.safety.pair_search): on clouds, grids, fast outliers and
obstacles it returns exactly the pairs that fail its radius test (1), as reading every pair does, and every
pair for which the filter's exact one-hold test needs a constraint is among them."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmshape.safety.barrier_kernels import least_accels
from swarmshape.safety.pair_search import candidate_pairs

OWN, BRAKING, D_S, HOLD = 7.8, 6.87, 5.0, 0.05


def radius_of(closing_mps, across_mps2, authority_mps2, safety_distance_m, period_s):
    """(1)'s right-hand side (m) in numpy, written out apart from the compiled search it checks."""
    margin = 17.0 / 16.0 * np.square(across_mps2) * period_s ** 3 / safety_distance_m
    return (safety_distance_m + closing_mps * period_s + 0.5 * across_mps2 * period_s ** 2
            + np.square(closing_mps + across_mps2 * period_s + margin) / (2.0 * authority_mps2) + 1e-6)


def _all_pairs(position, velocity, movable, cap, pinned):
    """Test (1) on every pair, in numpy: the reference."""
    i, j = np.triu_indices(position.shape[0], 1)
    keep = movable[i] | movable[j]
    i, j = i[keep], j[keep]
    gap = position[j] - position[i]
    distance = np.linalg.norm(gap, axis=1)
    closing = np.maximum(0.0, -np.einsum("ij,ij->i", velocity[j] - velocity[i], gap) / np.maximum(distance, 1e-300))
    both = movable[i] & movable[j]
    other = np.where(movable[i], cap[j], cap[i])
    across = np.where(both, cap[i] + cap[j], OWN + other)
    authority = np.where(both, np.where(pinned[i] | pinned[j], BRAKING, 2 * BRAKING),
                         np.maximum(BRAKING - other, 0.1 * BRAKING))
    needed = (distance < 1e-12) | (distance < radius_of(closing, across, authority, D_S, HOLD))
    return np.column_stack([i[needed], j[needed]]), (i, j, distance, closing, across, authority, both, other)


def _state(kind, rng, n):
    if kind == "cloud":  # a scattered start converging: fast relative motion
        position = rng.normal(0, 60.0, (n, 3))
        velocity = -0.3 * position + rng.normal(0, 5.0, (n, 3))
    elif kind == "grid":  # a show: 6 m apart, slow
        side = int(np.ceil(n ** (1 / 3)))
        grid = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n] * 6.0
        position, velocity = grid + rng.normal(0, 0.5, (n, 3)), rng.normal(0, 3.0, (n, 3))
    else:  # a grid with a few very fast drones and one far away
        position = rng.uniform(0, 80.0, (n, 3))
        velocity = rng.normal(0, 1.0, (n, 3))
        velocity[:3] = rng.normal(0, 60.0, (3, 3))
        position[3] = (5000.0, -3000.0, 20.0)
    return position, velocity


@pytest.mark.parametrize("kind", ["cloud", "grid", "outliers"])
@pytest.mark.parametrize("obstacles", [0, 2])
def test_the_search_finds_exactly_the_pairs_that_every_pair_read_finds(kind, obstacles):
    rng = np.random.default_rng(7)
    n = 400
    position, velocity = _state(kind, rng, n)
    movable = np.ones(n, bool)
    movable[n - obstacles:] = False
    cap = np.where(movable, OWN, 3.0)
    velocity[~movable] *= 20.0  # a leader flying fast through the swarm
    pinned = rng.random(n) < 0.05  # their pairs count on one drone's braking
    found = candidate_pairs(position, velocity, movable, cap, OWN, BRAKING, D_S, HOLD, pinned)
    expected, _ = _all_pairs(position, velocity, movable, cap, pinned)
    assert found.shape[0] > 0
    assert np.array_equal(found, expected[np.lexsort((expected[:, 1], expected[:, 0]))])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 60), spread=st.floats(1.0, 300.0),
       speed=st.floats(0.0, 80.0))
def test_every_pair_the_exact_test_constrains_is_found(seed, n, spread, speed):
    """A pair left out must be one whose least relative acceleration is −inf (no constraint) at the
    authority the filter holds it with."""
    rng = np.random.default_rng(seed)
    position = rng.uniform(0, spread, (n, 3))
    velocity = rng.normal(0, 1.0, (n, 3)) * rng.uniform(0, speed, (n, 1))
    movable = rng.random(n) > 0.1
    cap = np.where(movable, OWN, rng.uniform(0.0, 5.0, n))
    pinned = rng.random(n) < 0.2
    found = candidate_pairs(position, velocity, movable, cap, OWN, BRAKING, D_S, HOLD, pinned)
    found_keys = set(map(tuple, found.tolist()))
    _, (i, j, distance, closing, across, authority, both, other) = _all_pairs(position, velocity, movable, cap,
                                                                              pinned)
    gap = position[j] - position[i]
    rate = np.einsum("ij,ij->i", velocity[j] - velocity[i], gap) / np.maximum(distance, 1e-300)
    margin = 17 / 16 * across ** 2 * HOLD ** 3 / D_S
    least = least_accels(distance - D_S, rate, authority, margin, -across, np.full(i.size, 1e9), HOLD)
    for pair in np.column_stack([i, j])[np.isfinite(least) | (least > 0)].tolist():
        assert tuple(pair) in found_keys


def test_fewer_than_two_drones_have_no_pairs():
    one = np.zeros((1, 3))
    assert candidate_pairs(one, one, np.ones(1, bool), np.full(1, OWN), OWN, BRAKING, D_S, HOLD).shape == (0, 2)
