"""Show scale, parts 2-3: continuous separation, streamed recordings, the show scenario scaled down, and
the show transition's sparse assignment (its coarse start) against scipy's exact one."""

import json
import math
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment as scipy_lsa
from scipy.spatial import cKDTree

from swarmshape.assignment import assign, cost_matrix, verify, verify_points
from swarmshape.assignment.sparse.coarse import MULTISCALE_MIN
from swarmshape.cli import main
from swarmshape.model.formations import sphere_formation, torus_formation
from swarmshape.sim.recorder import StreamRecorder, open_recording
from swarmshape.safety.monitor import SafetyLimits, SafetyMonitor
from swarmshape.model import ScenarioError, resolve_scenario, scenario_from_dict
from swarmshape.safety.separation import segment_minimum
from swarmshape.sim.loop import SimulationError, simulate

vector = st.lists(st.floats(-50, 50, allow_nan=False), min_size=3, max_size=3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(vector, vector, vector, st.floats(1e-3, 2.0))
def test_segment_minimum_is_the_true_minimum_of_the_quadratic_path(r0, v, a, dt):
    d2, tau = segment_minimum(r0, v, a, dt)
    samples = np.linspace(0.0, dt, 20001)
    path = r0 + samples[:, None] * v + 0.5 * samples[:, None] ** 2 * a
    sampled = (path ** 2).sum(axis=1)
    at_tau = r0 + tau * v + 0.5 * tau * tau * a
    assert 0.0 <= tau <= dt
    assert d2 == pytest.approx(float(at_tau @ at_tau), rel=1e-9, abs=1e-9)  # the reported moment gives it
    assert d2 <= sampled.min() + 1e-9  # never above any sample ...
    step = dt / 20000
    slope = np.linalg.norm(v) + np.linalg.norm(a) * dt
    assert math.sqrt(d2) >= math.sqrt(sampled.min()) - slope * step - 1e-9  # ... nor below what sampling allows


def test_monitor_catches_a_pair_that_passes_through_between_two_samples():
    """Two drones swap places within one 1 s step at 20 m/s: both samples are 20 m apart."""
    monitor = SafetyMonitor(2, SafetyLimits(5.0))
    velocity = np.array([[20.0, 0, 0], [-20.0, 0, 0]])
    monitor.update(0.0, np.array([[-10.0, 0.3, 0], [10.0, 0, 0]]), velocity, np.zeros((2, 3)))
    monitor.update(1.0, np.array([[10.0, 0.3, 0], [-10.0, 0, 0]]), velocity, np.zeros((2, 3)))
    report = monitor.report()
    assert report["min_separation_m"] == pytest.approx(0.3)
    assert report["min_separation_at_s"] == pytest.approx(0.5)
    assert report["close_pairs"] == 1 and not report["checks"]["separation"]
    assert report["closest_pairs"][0]["first_at_s"] == pytest.approx((20 - math.sqrt(25 - 0.09)) / 40)


@pytest.mark.parametrize("n", [60, 700])  # all pairs, and the k-d tree's candidate pairs
def test_continuous_check_agrees_with_fine_sampling_on_a_random_swarm(n, monkeypatch):
    rng = np.random.default_rng(n)
    position = rng.uniform(0, 10 * n ** (1 / 3), (n, 3))
    velocity = rng.normal(0, 3, (n, 3))
    accel = rng.normal(0, 2, (n, 3))
    coarse, fine = SafetyMonitor(n, SafetyLimits(1.0)), SafetyMonitor(n, SafetyLimits(1.0))
    steps, dt = 4, 0.25
    for monitor, substeps in ((coarse, 1), (fine, 8)):  # the same quadratic paths, sampled 8x as often
        for k in range(steps * substeps + 1):
            tau = k * dt / substeps
            monitor.update(tau, position + velocity * tau + 0.5 * accel * tau ** 2, velocity + accel * tau, accel)
    best = math.inf
    for tau in np.linspace(0, steps * dt, 2001):
        p = position + velocity * tau + 0.5 * accel * tau ** 2
        best = min(best, float(cKDTree(p).query(p, k=2)[0][:, 1].min()))
    report, finer = coarse.report(), fine.report()
    assert report["min_separation_m"] <= best + 1e-9
    assert report["min_separation_m"] >= best - 0.01  # sampling at 0.5 ms finds it within 1 cm
    # continuous means exact between samples: a check of the samples alone would report a larger minimum at 4 than at 32
    assert report["min_separation_m"] == pytest.approx(finer["min_separation_m"], rel=1e-9)
    assert report["min_separation_at_s"] == pytest.approx(finer["min_separation_at_s"], abs=1e-9)
    assert report["close_pairs"] == finer["close_pairs"]


def test_stream_recording_matches_memory_and_keeps_units(tmp_path):
    scenario = resolve_scenario("exp2", ["duration_s=3.0", "events=[{at_s=1.0, formation='lines'}]"])
    memory = simulate(scenario)
    path = tmp_path / "trajectories.h5"
    streamed = simulate(scenario, recorder=lambda frames, drones: StreamRecorder(path, frames, drones, chunk_frames=7))
    assert streamed.recording == str(path)
    a, b = memory.summary(), streamed.summary()
    for summary in (a, b):
        summary.pop("wall_time_s"), summary.pop("assignment_solve_ms"), summary.pop("safety_filter_ms", None)
    assert b.pop("max_thrust_n") == pytest.approx(a.pop("max_thrust_n"), rel=1e-6)  # read from float32 thrust
    assert a == b  # every other figure is independent of where the histories went
    stored = open_recording(path)
    assert stored["position"].dtype == np.float32 and stored["position"].attrs["unit"] == "m"
    np.testing.assert_allclose(stored["position"][:], memory.position, rtol=1e-6, atol=1e-3)
    np.testing.assert_array_equal(stored["slot_of"][:], memory.slot_of)
    np.testing.assert_array_equal(stored["slot_distance"][:], memory.slot_distance)
    assert stored["time"].shape == memory.time.shape


def test_an_interrupted_streamed_run_keeps_every_frame_up_to_the_stop(tmp_path, monkeypatch):
    import swarmshape.sim.loop as simulation

    calls = {"n": 0}
    real = simulation.thrust_vector

    def stop_later(*args):
        calls["n"] += 1
        if calls["n"] == 13:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(simulation, "thrust_vector", stop_later)
    scenario = resolve_scenario("exp1", ["duration_s=3.0", "swarm.n_drones=12"])
    path = tmp_path / "t.h5"
    with pytest.raises(SimulationError) as caught:
        simulate(scenario, recorder=lambda frames, drones: StreamRecorder(path, frames, drones, chunk_frames=5))
    partial = caught.value.partial
    assert caught.value.interrupted and not partial.completed
    assert open_recording(path)["position"].shape == (12, 12, 3) == partial.position.shape


def test_torus_slots_lie_on_the_surface_evenly_spaced():
    formation = torus_formation(5000, radius_m=60.0, tube_radius_m=20.0)
    offsets = formation.offsets
    assert offsets.shape == (5000, 3)
    spoke = np.hypot(offsets[:, 0], offsets[:, 1])
    np.testing.assert_allclose(np.hypot(spoke - 60.0, offsets[:, 2]), 20.0, atol=1e-9)
    gaps = cKDTree(offsets).query(offsets, k=2)[0][:, 1]
    assert gaps.min() >= 0.85 * np.median(gaps)  # near-uniform: no clumps
    with pytest.raises(ValueError, match="tube_radius_m"):
        torus_formation(10, radius_m=5.0, tube_radius_m=5.0)


SHOW_COARSE_DRONES = MULTISCALE_MIN + 100  # the sparse solvers start from a coarse solve from MULTISCALE_MIN on
LOST = 50


def _show_transition(kind):
    """show16k's sphere -> torus transition at ``SHOW_COARSE_DRONES`` drones (scaled radii):
    ``lost``: 50 drones missing (empty slots), ``spares``: 50 slots fewer (spare drones)."""
    n = SHOW_COARSE_DRONES
    sphere = sphere_formation(n, radius_m=50.0).offsets
    torus = torus_formation(n, radius_m=45.0, tube_radius_m=18.0).offsets
    keep = np.sort(np.random.default_rng(18).permutation(n)[: n - LOST])
    return {"square": (sphere, torus), "lost": (sphere[keep], torus), "spares": (sphere, torus[keep])}[kind]


@pytest.mark.parametrize("kind, objective", [("square", "sum_squared"), ("lost", "sum"), ("spares", "sum_squared"),
                                             ("square", "bottleneck")])
def test_the_coarse_start_is_exact_against_scipy_on_the_show_transition(kind, objective):
    """The sparse path from MULTISCALE_MIN drones starts from a coarse solve; its result must have
    scipy's optimal total on the dense matrix (for bottleneck: scipy's least total among the
    matchings within our bottleneck, which the dense certificate proves least)."""
    import swarmshape.assignment.sparse.rectangular as rectangular
    import swarmshape.assignment.sparse.scale as scale

    positions, slots = _show_transition(kind)
    with mock.patch.object(scale, "coarse_start", wraps=scale.coarse_start) as square_start, \
            mock.patch.object(rectangular, "coarse_start", wraps=rectangular.coarse_start) as rectangular_start:
        result = assign(positions, slots, objective=objective)
    assert result.method == "sparse" and square_start.call_count + rectangular_start.call_count >= 1
    cost = cost_matrix(positions, slots, objective)
    assert verify_points(positions, slots, result) and verify(cost, result)
    if objective == "bottleneck":  # scipy's least total within the bottleneck is the tie-break's
        cost = np.where(cost <= result.cost * (1 + 1e-9), cost, np.inf)
    rows, cols = scipy_lsa(cost)
    exact = float(cost[rows, cols].sum())
    ours = result.total_distance_m if objective == "bottleneck" else result.cost
    assert ours == pytest.approx(exact, rel=1e-12)
    assigned = np.nonzero(result.slot_of >= 0)[0]
    assert assigned.size == min(positions.shape[0], slots.shape[0]) == rows.size
    assert np.unique(result.slot_of[assigned]).size == assigned.size


def test_hovering_leader_is_allowed_and_a_moving_one_needs_a_distinct_target():
    base = {"name": "h", "duration_s": 1.0, "formation": "s", "swarm": {"n_drones": 3},
            "formations": {"s": {"shape": "sphere"}}}
    hover = {"start_m": [0, 0, 10], "target_m": [0, 0, 10], "start_speed_mps": 0, "target_speed_mps": 0}
    result = simulate(scenario_from_dict({**base, "leader": hover}))
    np.testing.assert_array_equal(result.position[:, 0], np.tile([0.0, 0.0, 10.0], (result.time.size, 1)))
    with pytest.raises(ScenarioError, match="target_m must differ"):
        scenario_from_dict({**base, "leader": {**hover, "start_speed_mps": 1.0}})


SMALL_SHOW = ["swarm.n_drones=300", "formations.grid.columns=17", "formations.sphere.radius_m=16.0",
              "formations.torus.radius_m=13.0", "formations.torus.tube_radius_m=6.5",
              "formations.grid.offset_m=[0.0, 0.0, -30.0]", "leader.start_m=[0.0, 0.0, 30.0]",
              "leader.target_m=[0.0, 0.0, 30.0]", "events=[{at_s=1.0, formation='sphere'}, {at_s=14.0, formation='torus'}]",
              "duration_s=26.0"]


def test_show_scaled_down_flies_both_shapes_safely_and_streams(tmp_path):
    """show16k at 300 drones: take-off grid -> sphere -> torus, safe transitions, 0 close pairs,
    streamed to HDF5 + Parquet from the CLI, figures drawn from the stream."""
    import pyarrow.parquet as pq

    out = tmp_path / "show"
    args = ["run", "show16k", "--out", str(out), "--quiet", "--record", "stream"]
    assert main(args + [x for s in SMALL_SHOW for x in ("--set", s)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [p["formation"] for p in summary["phases"]] == ["grid", "sphere", "torus"]
    assert all(p["assembled_s"] is not None for p in summary["phases"])
    assert [t["at_s"] for t in summary["transitions"]] == [0.0, 1.0, 14.0]  # take-off grid held, then two shapes
    assert all(t["capt_precondition"] for t in summary["transitions"])
    assert summary["close_pairs"] == 0 and summary["safety"]["passed"]
    assert summary["min_separation_m"] >= summary["safety_distance_m"]
    assert not (out / "trajectories.csv").exists() and not (out / "trajectories.npz").exists()
    stored = open_recording(out / "trajectories.h5")
    frames = stored["time"].shape[0]
    table = pq.read_table(out / "trajectories.parquet")
    assert table.num_rows == frames * 300
    last = table.slice((frames - 1) * 300, 300).to_pydict()
    np.testing.assert_array_equal(np.column_stack([last["x_m"], last["y_m"], last["z_m"]]), stored["position"][-1])
    for name in ("trajectories_xy.png", "formation_error.png", "snapshots.png"):
        assert (out / name).stat().st_size > 10_000
