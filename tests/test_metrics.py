"""Metrics on hand-made histories."""

from types import SimpleNamespace

import numpy as np
import pytest

import swarmshape.analysis.metrics as metrics
from swarmshape.analysis.metrics import phase_metrics, settle_time, steady_error, tracked_follower, worst_slot_distance


def test_settle_time_cases():
    t = np.arange(6) * 0.5
    assert settle_time(t, np.array([5, 3, 0.5, 2, 0.2, 0.1]), 1.0) == pytest.approx(2.0)
    assert settle_time(t, np.array([0.1] * 6), 1.0) == 0.0
    assert settle_time(t, np.array([0.1, 0.1, 0.1, 0.1, 0.1, 3]), 1.0) is None
    assert settle_time(t, np.array([np.nan, 0.1, 0.1, 0.1, 0.1, 0.1]), 1.0) == pytest.approx(0.5)
    two = np.array([[0.1, 5], [0.1, 0.1], [0.1, 0.1], [0.1, 0.1], [0.1, 0.1], [0.1, 0.1]])
    assert settle_time(t, two, 1.0) == pytest.approx(0.5)


def hand_made_result():
    """Leader + 2 followers over 5 frames at 1 s; a formation switch at t = 2 s."""
    time = np.arange(5.0)
    position = np.zeros((5, 3, 3))
    slot = np.zeros((5, 3, 3))
    slot[:, 0] = np.nan
    # follower 1: x error 10, 3, 0.5 | after switch 4, 0.2
    position[:, 1, 0] = [10, 3, 4, 0.2, 0.0]
    position[:, 1, 1] = [2, 0.5, 0.1, 0.1, 0.1]
    # follower 2: always within tolerance except right after the switch
    position[:, 2, 2] = [0.5, 0.5, 2.5, 0.5, 0.5]
    scenario = SimpleNamespace(tolerance_m=1.0, tracked_follower=1)
    return SimpleNamespace(time=time, position=position, slot_position=slot, scenario=scenario,
                           slot_distance=np.linalg.norm(position - slot, axis=2), phases=[("v", 0.0), ("lines", 2.0)])


def test_phase_metrics_on_hand_made_history():
    phases = phase_metrics(hand_made_result())
    assert [p["formation"] for p in phases] == ["v", "lines"]
    assert phases[0]["assembled_s"] is None  # frame 1 (t=1) still has error 3 m: never settles in phase
    assert phases[1]["start_s"] == 2.0
    assert phases[1]["assembled_s"] == pytest.approx(1.0)
    assert phases[1]["max_error_after_assembly_m"] == pytest.approx(0.5)  # follower 2 stays at 0.5 m


def test_tracked_follower_per_axis():
    tracked = tracked_follower(hand_made_result())
    assert tracked["id"] == 1
    assert tracked["initial_error_m"] == [10.0, 2.0, 0.0]
    assert tracked["convergence_s"][1] == pytest.approx(1.0)
    assert tracked["convergence_s"][2] == 0.0
    assert tracked["convergence_s"][0] is None  # first phase ends with 3 m on x


@pytest.mark.parametrize("seed", range(4))
def test_block_by_block_figures_equal_the_whole_array_ones(monkeypatch, seed):
    """A streamed recording is read in blocks of frames: the figures (worst per frame, the exact
    95th percentile from two histogram passes, mean, max) must equal the one-block computation."""
    rng = np.random.default_rng(seed)
    frames, drones = 37, 11
    distance = rng.exponential(2.0, (frames, drones))
    distance[rng.random((frames, drones)) < 0.1] = np.nan
    distance[5, 3] = distance[6, 4] = 1.2345  # ties
    result = SimpleNamespace(time=np.arange(frames) * 0.5, slot_distance=distance)
    phases = [{"start_s": 0.0, "assembled_s": 3.0}]
    whole_worst, whole = worst_slot_distance(result), steady_error(result, phases)
    monkeypatch.setattr(metrics, "BLOCK_VALUES", 3 * drones * 4)  # blocks of 4 frames
    assert len(metrics.frame_blocks(result)) == 10
    np.testing.assert_array_equal(worst_slot_distance(result), whole_worst)
    blocks = steady_error(result, phases)
    kept = distance[result.time >= 3.0]
    kept = kept[~np.isnan(kept)]
    assert blocks["p95_m"] == whole["p95_m"] == np.percentile(kept, 95)
    assert blocks["max_m"] == whole["max_m"] == kept.max()
    assert blocks["mean_m"] == pytest.approx(whole["mean_m"], rel=1e-12)
