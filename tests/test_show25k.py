"""The built-in 25,000-drone show, at a size a test can fly: the whole timeline, back on the ground."""

import numpy as np

from swarmshape.model import resolve_scenario
from swarmshape.sim.loop import simulate


def test_show25k_flies_its_timeline_and_lands_back_on_its_grid():
    scenario = resolve_scenario("show25k", ["swarm.n_drones=300", "formations.grid.columns=18"])
    assert scenario.name == "show25k" and resolve_scenario("show25k").swarm.n_drones == 25_000
    result = simulate(scenario)
    summary = result.summary()
    assert [p["formation"] for p in summary["phases"]] == ["grid", "sphere", "torus", "grid"]
    assert all(p["assembled_s"] is not None for p in summary["phases"])
    assert [t["capt_precondition"] for t in summary["transitions"][1:]] == [True, True, True]
    assert summary["close_pairs"] == 0 and summary["min_separation_m"] >= scenario.safety_distance_m
    followers = result.position[-1, 1:]
    assert np.abs(followers[:, 2]).max() <= scenario.tolerance_m  # on the ground (z = 0) again
    start = result.position[0, 1:]
    assert np.sort(np.round(followers[:, :2] / 3.0), axis=0).tolist() == np.sort(np.round(start[:, :2] / 3.0),
                                                                                axis=0).tolist()
