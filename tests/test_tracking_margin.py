"""Safe transitions with tracking error: the spread a plan tolerates, the margin that buys it, the report."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from swarmshape.model import resolve_scenario
from swarmshape.safety import plan_safe_transition
from swarmshape.sim.loop import simulate


def _grid(count, spacing, z=0.0):
    side = int(np.ceil(np.sqrt(count)))
    k = np.arange(count)
    return np.column_stack([(k % side) * spacing, (k // side) * spacing, np.full(count, z)]) - [side, side, 0]


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), margin=st.sampled_from([0.0, 0.3, 0.6]))
def test_errors_within_the_tolerated_spread_keep_the_safety_distance(seed, margin):
    """Followers anywhere within ``tolerated_spread_m`` of a common offset from their references
    never come closer than the safety distance, at any point of the plan."""
    rng = np.random.default_rng(seed)
    starts = _grid(30, 6.0) + [0.0, 0.0, 40.0]
    goals = rng.permutation(_grid(30, 5.0)) @ np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1.0]]) + [10.0, 0.0, 60.0]
    plan = plan_safe_transition(0.0, starts, goals, 2.0, 4.0, tracking_margin_m=margin)
    assert plan.precondition_holds
    spread = plan.tolerated_spread_m
    assert spread >= margin - 1e-12
    common = rng.normal(0.0, 5.0, 3)  # a lag the whole formation shares costs nothing
    for t in np.linspace(0.0, plan.duration_s, 40):
        reference = plan.reference(t)[0]
        nearest = cKDTree(reference).query(reference, k=2)[1][:, 1]
        direction = reference[nearest] - reference  # the worst case: every drone towards its nearest neighbour
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        flown = reference + common + direction * spread
        assert pdist(flown).min() >= 2.0 - 1e-9


def test_a_margin_the_formation_cannot_give_fails_the_precondition():
    starts, goals = _grid(16, 3.0) + [0.0, 0.0, 30.0], _grid(16, 3.0) + [0.0, 0.0, 50.0]
    tight = plan_safe_transition(0.0, starts, goals, 2.0, 4.0)
    assert tight.precondition_holds
    assert tight.tolerated_spread_m == pytest.approx((3.0 / np.sqrt(2) - 2.0) / 2)
    assert not plan_safe_transition(0.0, starts, goals, 2.0, 4.0, tracking_margin_m=0.1).precondition_holds
    with pytest.raises(ValueError, match="tracking_margin_m"):
        plan_safe_transition(0.0, starts, goals, 2.0, 4.0, tracking_margin_m=-1.0)


def test_a_run_reports_its_tracking_spread_against_the_plans_tolerance():
    scenario = resolve_scenario("exp2", ["assignment.transition=safe", "swarm.n_drones=30", "duration_s=25",
                                         "assignment.tracking_margin_m=1.5"])
    plan = simulate(scenario).transitions[-1]
    assert plan["capt_precondition"] and plan["tolerated_spread_m"] >= 1.5
    assert 0.0 < plan["max_tracking_spread_m"] <= plan["max_tracking_error_m"] + 1e-9
