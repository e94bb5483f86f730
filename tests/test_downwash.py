"""The downwash metric (``safety.vertical_scale``): one ellipsoid ``sqrt(Δx² + Δy² + (Δz/s)²) >= D_s``
used alike by the barrier filter, the safety monitor (so ``swarmshape check``), safe (CAPT)
transitions and ``check-show``; 1 keeps spheres."""

import math
import re
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from swarmshape.cli import main
from swarmshape.formations import circle_formation, lines_formation
from swarmshape.model import resolve_scenario
from swarmshape.safety import SafetyLimits, SafetyMonitor, plan_safe_transition
from swarmshape.shows import ShowLimits, check_show, load_show
from swarmshape.sim import setup
from swarmshape.sim.loop import simulate

from test_check_show import T, write_csv_show


def _metric_distances(points, scale):
    return pdist(points * [1.0, 1.0, 1.0 / scale])


def test_the_monitor_measures_pairs_stacked_above_each_other_in_the_metric():
    """Two drones hovering 10 m apart vertically: apart as spheres of 5 m, 3.33 m apart with s = 3."""
    position = np.array([[0, 0, 20.0], [0, 0, 30.0], [6.0, 0, 20.0]])
    still = np.zeros_like(position)
    reports = {}
    for scale in (1.0, 3.0):
        monitor = SafetyMonitor(3, SafetyLimits(5.0, vertical_scale=scale))
        for t in (0.0, 0.05, 0.1):
            monitor.update(t, position, still, still)
        reports[scale] = monitor.report()
    assert reports[1.0]["checks"]["separation"] and reports[1.0]["min_separation_m"] == pytest.approx(6.0)
    assert not reports[3.0]["checks"]["separation"]
    assert reports[3.0]["min_separation_m"] == pytest.approx(10 / 3)
    assert reports[3.0]["closest_pair"] == [0, 1]
    assert reports[3.0]["closest_pairs"][0]["where_m"] == pytest.approx([0, 0, 25.0])  # in the world
    assert reports[3.0]["limits"]["vertical_scale"] == 3.0


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("scale", [3.0, 0.5])
def test_safe_transitions_keep_the_proven_distance_in_the_metric(seed, scale):
    rng = np.random.default_rng(seed)
    n, safety = int(rng.integers(5, 40)), 5.0
    need = math.sqrt(2) * safety
    starts = circle_formation(n, radius_m=rng.uniform(50, 150)).offsets + [0, 0, 5.0]
    goals = lines_formation(n, spacing_m=need * 1.5, line_spacing_m=need * 1.5).offsets
    goals = goals[:, [0, 2, 1]]  # the lines stand in a vertical plane: the metric matters
    goals[:, 2] *= max(scale, 1.0)
    starts = starts * max(1.0, need / _metric_distances(starts, scale).min())
    plan = plan_safe_transition(0.0, starts, goals, safety, max_accel_mps2=50.0, vertical_scale=scale)
    times = np.linspace(0, plan.duration_s, 300)
    assert plan.precondition_holds  # starts and goals 2√2 R apart in the metric, the leader cleared
    closest = min(_metric_distances(plan.reference(t)[0], scale).min() for t in times)
    assert closest >= safety - 1e-9
    np.testing.assert_allclose(plan.reference(0.0)[0], starts, atol=1e-9)  # waypoints in the world
    accel = max(np.linalg.norm(plan.reference(t)[2], axis=1).max() for t in times)
    assert accel <= 0.5 * 50.0 + 1e-9  # the profile's share of a_max, in the world


def test_a_flat_plan_passes_as_spheres_and_fails_tall_ellipsoids():
    """Starts 8 m apart vertically: as spheres of 5 m they meet 2√2 R; with s = 3 they do not."""
    starts = np.array([[0, 0, 0.0], [0, 0, 8.0], [30, 0, 0.0], [30, 0, 8.0]]) + [0, 50, 0]
    goals = starts + [0, 40.0, 0]
    assert plan_safe_transition(0.0, starts, goals, 5.0, max_accel_mps2=10.0).precondition_holds
    tall = plan_safe_transition(0.0, starts, goals, 5.0, max_accel_mps2=10.0, vertical_scale=3.0)
    assert not tall.precondition_holds and tall.min_start_gap_m == pytest.approx(8 / 3)


def test_check_show_measures_a_vertical_pass_in_the_metric(tmp_path, capsys):
    """Alpha flies over Bravo 4 m above it: apart by Studio's 3 m, not with vertical scale 2 (2 m)."""
    alpha = np.stack([8 * (T - 1.1), np.zeros_like(T), np.full_like(T, 54.0)], axis=1)
    bravo = np.stack([-8 * (T - 1.1), np.zeros_like(T), np.full_like(T, 50.0)], axis=1)
    path = write_csv_show(tmp_path / "over.zip", {"Alpha": (T, alpha), "Bravo": (T, bravo)})
    assert main(["check-show", str(path)]) == 0
    capsys.readouterr()
    assert main(["check-show", str(path), "--vertical-scale", "2"]) == 1
    out = capsys.readouterr().out
    assert "Alpha & Bravo 2.000 m at 1.100 s" in out and "vertical scale 2" in out
    result = check_show(load_show(path), ShowLimits(vertical_scale=2.0))
    assert result.violation("proximity").values[0] == pytest.approx(2.0, abs=1e-6)
    assert main(["check-show", str(path), "--vertical-scale", "0"]) == 2
    assert "--vertical-scale: must be positive" in capsys.readouterr().err


def test_a_run_with_tall_ellipsoids_keeps_them_apart(monkeypatch):
    """Experiment 1 with s = 2: the filter holds the ellipsoids; filtered as spheres, the same run
    comes closer than 5 m in the metric."""
    scenario = resolve_scenario("exp1", ["duration_s=25", "safety.vertical_scale=2"])
    summary = simulate(scenario).summary()
    safety = summary["safety"]
    assert safety["limits"]["vertical_scale"] == 2.0
    assert safety["checks"]["separation"] and safety["min_separation_m"] >= 5.0 - 1e-6
    assert summary["safety_filter"]["infeasible_steps"] == 0
    spheres = setup.barrier_filter
    monkeypatch.setattr(setup, "barrier_filter", lambda s, period: replace(spheres(s, period), vertical_scale=1.0))
    assert simulate(scenario).summary()["safety"]["min_separation_m"] < 5.0


@pytest.mark.parametrize("value", ["0", "-1", "nan", "1000"])
def test_bad_vertical_scale_is_one_line_exit_2(value, capsys):
    assert main(["run", "--set", f"safety.vertical_scale={value}", "--no-figures", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(r"safety\.vertical_scale", err[0])
