"""Spare drones park without touching: more followers than slots, CSV formations, safe transitions."""

import math

import numpy as np
import pytest

from swarmshape.model import scenario_from_dict
from swarmshape.sim import MatchingPolicy, simulate

SAFETY_M = 5.0


def random_points(count, rng):
    """``count`` offsets behind the leader (x < 0), every two and the leader >= 2√2 R apart."""
    gap = math.sqrt(2) * SAFETY_M * rng.uniform(1.0, 1.6)
    side = gap * math.sqrt(count) * 1.6
    points = np.empty((0, 3))
    while len(points) < count:
        p = np.array([-rng.uniform(gap, gap + side), rng.uniform(-side / 2, side / 2), rng.uniform(-side / 4, side / 4)])
        if np.linalg.norm(p) >= gap and (len(points) == 0 or np.linalg.norm(points - p, axis=1).min() >= gap):
            points = np.vstack([points, p])
    return points


def spare_scenario(tmp_path, seed, policy, followers=40, slots_after=30):
    """``followers`` drones on a random CSV formation, switched at t = 1 s to a random CSV of
    ``slots_after`` slots: the others become spares and park above it. The leader flies level at 50 m/s."""
    rng = np.random.default_rng(seed)
    paths = {}
    for name, count in (("start", followers), ("target", slots_after)):
        paths[name] = tmp_path / f"{name}-{seed}.csv"
        paths[name].write_text("x,y,z\n" + "\n".join(",".join(f"{v:.6f}" for v in p) for p in random_points(count, rng)))
    return scenario_from_dict({
        "name": "spares", "seed": seed, "duration_s": 25.0, "dt_s": 0.02, "control_period_s": 0.1,
        "record_period_s": 0.2, "safety_distance_m": SAFETY_M, "formation": "start",
        "swarm": {"n_drones": followers + 1, "initial": "formation", "initial_spread_m": 0.0},
        "vehicle": {"max_accel_mps2": 20.0, "max_speed_mps": 200.0}, "dynamics": {"thrust_cone": False},
        "leader": {"start_m": [0.0, 0.0, 500.0], "start_speed_mps": 50.0, "target_m": [5000.0, 0.0, 500.0],
                   "target_speed_mps": 50.0, "arrival_s": 100.0},
        "assignment": {"policy": policy, "transition": "safe"},  # the default objective: total distance
        "formations": {"start": {"shape": "csv", "path": str(paths["start"])},
                       "target": {"shape": "csv", "path": str(paths["target"])}},
        "events": [{"at_s": 1.0, "formation": "target"}],
    })


@pytest.mark.parametrize("seed, policy", [(0, "on_change"), (1, "on_change"), (2, "every_step")])
def test_parked_spares_never_meet(tmp_path, seed, policy):
    """They met (4-8 pairs at 0.00-0.01 m, at the parking height, ~7 s after the switch): after the
    transition the slots were kept by total distance against the slots one look-ahead ahead, where
    two spares parked one behind the other along the heading cost the same either way; the solver
    swapped them and they flew through each other."""
    result = simulate(spare_scenario(tmp_path, seed, policy))
    summary = result.summary()
    switch = summary["transitions"][-1]
    assert switch["at_s"] == 1.0 and switch["capt_precondition"]
    assert summary["close_pairs"] == 0 and summary["min_separation_m"] >= SAFETY_M
    spares = result.slot_of[-1, 1:] < 0
    assert spares.sum() == 10
    # nobody changed slot or parking place after the transition's own re-assignment at the switch
    assert (result.slot_changes[:, 0] == 1.0).all()
    parked = np.asarray(result.position)[-1, 1:][spares]
    leader = np.asarray(result.position)[-1, 0]
    assert (parked[:, 2] > leader[2] + 5.0).all()  # above the formation
    np.testing.assert_allclose(np.asarray(result.slot_distance)[-1, 1:][spares], 0.0, atol=0.05)  # on their places


def test_safe_mode_keeps_slots_by_the_objective_its_plans_are_proved_with():
    """Between transitions the safe mode keeps slots by squared distance: for drones on their
    places, a common shift of the places (the look-ahead) leaves that optimum where it is, where
    total distance ties every pair lined up along the shift."""
    from swarmshape.model import AssignmentConfig

    places = np.column_stack([-15.6 * np.arange(4.0), np.zeros(4), np.zeros(4)])  # one column along the heading
    ahead = places + [50.0, 0.0, 0.0]  # the places at t + 1 s at 50 m/s
    for objective in ("sum", "sum_squared", "bottleneck"):
        policy = MatchingPolicy(AssignmentConfig(objective=objective, transition="safe"), 5)
        policy.adopt(0.0, "key", np.arange(1, 5), np.arange(4))
        assert policy.update(0.1, "key", np.arange(1, 5), places, ahead).tolist() == [0, 1, 2, 3]
        assert policy.objective() == ("sum_squared", "exact")
    direct = MatchingPolicy(AssignmentConfig(objective="sum"), 5)
    assert direct.objective() == ("sum", "exact")
