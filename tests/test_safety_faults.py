"""Safety monitor, safe transitions, drone and leader loss, degraded links, interrupted runs."""

import json
import math

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.sim.faults import LeaderLink
from swarmshape.model.formations import circle_formation, lines_formation
from swarmshape.io import write_summary
from swarmshape.safety.monitor import PDIST_MAX_DRONES, SafetyLimits, SafetyMonitor
from swarmshape.model import resolve_scenario
from swarmshape.sim.loop import SimulationError, _check_finite, simulate
from swarmshape.safety.reactive import reactive_separation
from scipy.spatial.distance import pdist

from swarmshape.assignment import assign
from swarmshape.safety.capt import leader_clearance, plan_safe_transition

# Experiment 1's geometry with the paper's vehicle (a_max = 10 g, no thrust cone): these tests are about
# the fault and transition logic; what the cone changes is tested in test_thrust_cone.py
PAPER_VEHICLE = ["dynamics.thrust_cone=false", "safety.filter=none"]  # the paper: no filter either
SHORT = ["swarm.n_drones=25", "duration_s=30.0", "swarm.initial_spread_m=60.0"] + PAPER_VEHICLE


def test_monitor_finds_hand_made_near_miss_with_time_pair_and_place():
    monitor = SafetyMonitor(4, SafetyLimits(distance_m=5.5, max_speed_mps=15.0, min_altitude_m=0.0))
    for k in range(101):
        t = k * 0.1
        position = np.array([[0, 0, 100.0], [100, 0, 10.0], [-50 + 10 * t, 2.0, 10.0], [50 - 10 * t, -1.0, 10.0]])
        velocity = np.array([[0, 0, 0.0], [0, 0, 0.0], [10, 0, 0.0], [-10, 0, 0.0]])
        monitor.update(t, position, velocity, np.zeros((4, 3)))
    report = monitor.report()
    assert report["min_separation_m"] == pytest.approx(3.0)  # drones 2 and 3 pass 3 m apart
    assert report["min_separation_at_s"] == pytest.approx(5.0)
    assert report["closest_pair"] == [2, 3]
    assert report["close_pairs"] == 1
    pair = report["closest_pairs"][0]
    # continuously checked: the exact moment the gap 100 - 20 t first reached sqrt(5.5² - 3²), not a sample
    assert pair["drones"] == [2, 3] and pair["first_at_s"] == pytest.approx((100 - math.sqrt(5.5**2 - 9)) / 20, abs=1e-9)
    np.testing.assert_allclose(pair["where_m"], [0.0, 0.5, 10.0])
    assert report["checks"] == {"separation": False, "speed": True, "altitude_floor": True}
    assert not report["passed"]


def test_monitor_kd_tree_path_agrees_with_all_pairs(monkeypatch):
    import swarmshape.safety.monitor as safety

    rng = np.random.default_rng(0)
    n = PDIST_MAX_DRONES + 100  # above the switch-over: the k-d tree branch
    position = rng.uniform(0, 300, (n, 3))
    position[7] = position[8] + [0.5, 0.0, 0.0]  # at least one close pair for certain
    active = np.ones(n, dtype=bool)
    active[3] = False
    tree_calls = []
    real_tree = safety.cKDTree
    monkeypatch.setattr(safety, "cKDTree", lambda points: tree_calls.append(len(points)) or real_tree(points))
    large = SafetyMonitor(n, SafetyLimits(4.0))
    large.update(0.0, position, np.zeros((n, 3)), np.zeros((n, 3)), active)
    large.report()  # closes the interval: the separation check runs
    # the k-d tree path ran on the flying drones for their pairs, then on the flying and the lost (3) apart
    assert tree_calls == [n - 1, n - 1, 1]
    monkeypatch.setattr(safety, "PDIST_MAX_DRONES", 10 * n)  # same input through the all-pairs kernel
    small = SafetyMonitor(n, SafetyLimits(4.0))
    small.update(0.0, position, np.zeros((n, 3)), np.zeros((n, 3)), active)
    small.report()
    assert tree_calls == [n - 1, n - 1, 1]
    assert large.min_separation_m == pytest.approx(small.min_separation_m)
    assert large.closest_pair == small.closest_pair == (7, 8)
    assert set(large.pairs) == set(small.pairs) and len(large.pairs) >= 1
    assert all(3 not in pair for pair in large.pairs)  # the lost drone is checked apart, against flying ones
    nearest = np.linalg.norm(np.delete(position, 3, axis=0) - position[3], axis=1).min()
    assert large.falling["min_m"] == small.falling["min_m"] == pytest.approx(nearest)
    assert 3 in large.falling["pair"] and large.falling["pair"] == small.falling["pair"]
    for key, record in large.pairs.items():
        assert record["min_distance_m"] == pytest.approx(small.pairs[key]["min_distance_m"])


@pytest.mark.parametrize("n", [4, PDIST_MAX_DRONES + 10])
def test_monitor_fails_separation_for_a_non_finite_position(n):
    position = np.arange(3.0 * n).reshape(n, 3) * 100.0
    position[2] = [np.nan, 0.0, 0.0]
    monitor = SafetyMonitor(n, SafetyLimits(5.0))
    monitor.update(1.5, position, np.zeros((n, 3)), np.zeros((n, 3)))
    report = monitor.report()
    assert report["checks"]["separation"] is False and not report["passed"]
    assert report["non_finite_position"] == {"at_s": 1.5, "drones": [2]}
    assert math.isfinite(report["min_separation_m"])  # the others are still measured


@pytest.mark.parametrize("seed", range(25))
def test_capt_straight_lines_keep_the_proven_distance(seed):
    rng = np.random.default_rng(seed)
    n, safety = int(rng.integers(5, 60)), 5.0
    need = 2 * math.sqrt(2) * safety / 2
    starts = circle_formation(n, radius_m=rng.uniform(50, 150)).offsets
    goals = lines_formation(n, spacing_m=need * rng.uniform(1.0, 2.0), line_spacing_m=need * rng.uniform(1.0, 2.0)).offsets
    from scipy.spatial.distance import pdist
    starts = starts * max(1.0, need / pdist(starts).min())  # CAPT-valid: starts and goals >= 2√2 R apart
    plan = plan_safe_transition(0.0, starts, goals, safety, max_accel_mps2=50.0)
    assert plan.min_start_gap_m >= need - 1e-9 and plan.min_goal_gap_m >= need - 1e-9
    closest = min(pdist(plan.reference(t)[0]).min() for t in np.linspace(0, plan.duration_s, 400))
    assert closest >= safety - 1e-9
    # the shared profile respects the acceleration share of a_max
    accel = max(np.linalg.norm(plan.reference(t)[2], axis=1).max() for t in np.linspace(0, plan.duration_s, 50))
    assert accel <= 0.5 * 50.0 + 1e-9


def test_reactive_layer_slows_an_approaching_pair():
    position = np.array([[0, 0, 0.0], [8, 0, 0.0], [100, 0, 0.0]])
    velocity = np.array([[5, 0, 0.0], [-5, 0, 0.0], [0, 0, 0.0]])
    accel = np.zeros((3, 3))
    adjusted = reactive_separation(position, velocity, accel, 5.0, 20.0)
    assert adjusted[0, 0] < 0 < adjusted[1, 0]  # pushed apart along their axis
    np.testing.assert_array_equal(adjusted[2], 0.0)  # bystander untouched
    receding = reactive_separation(position, -velocity, accel, 5.0, 20.0)
    np.testing.assert_array_equal(receding, 0.0)


def test_drone_loss_recovers_and_counts_add_up():
    scenario = resolve_scenario("exp1", SHORT + ["faults.losses=[{at_s=15.0, lose=[2, 5, 9]}, {at_s=20.0, lose=[1]}]"])
    result = simulate(scenario)
    summary = result.summary()
    assert [f["lost"] for f in summary["faults"]] == [[2, 5, 9], [1]]
    assert all(f["recovery_s"] is not None for f in summary["faults"])
    last = result.slot_of[-1]
    assert (last[[1, 2, 5, 9]] == -1).all() and not result.alive[-1, [1, 2, 5, 9]].any()
    # every alive follower holds a distinct slot of the re-generated formation: none left without one
    for frame in range(result.time.size):
        flying = np.nonzero(result.alive[frame])[0]
        followers = flying[flying != result.leader_id[frame]]
        slots = result.slot_of[frame, followers]
        assert (slots >= 0).all() and np.unique(slots).size == followers.size
        assert slots.max() < followers.size
    assert summary["phases"][-1]["final_max_error_m"] <= scenario.tolerance_m


def test_leader_loss_promotes_closest_follower_and_recovers():
    scenario = resolve_scenario("exp1", SHORT + ["faults.losses=[{at_s=15.0, lose=[0]}]", "faults.failover_delay_s=0.5"])
    result = simulate(scenario)
    faults = result.summary()["faults"]
    assert faults[0]["leader_lost"] and faults[1]["new_leader"] is not None
    assert faults[1]["time_without_leader_s"] == pytest.approx(0.5)
    assert faults[0]["recovery_s"] is not None and faults[0]["recovery_s"] >= 0.5
    frame, promoted = (int(np.searchsorted(result.time, t - 1e-9)) for t in (15.0, 15.5))
    new = faults[1]["new_leader"]
    # the documented rule: the follower closest (at promotion) to the lost leader's last position
    gaps = np.linalg.norm(result.position[promoted, 1:] - result.position[frame, 0], axis=1)
    assert new == 1 + int(np.argmin(gaps))
    assert result.leader_id[-1] == new and (result.leader_id[frame + 1:frame + 5] == -1).any()
    # the new leader flies the plan: it ends near the planned leader position
    planned = result.leader_plan.state(result.time[-1])[0]
    assert np.linalg.norm(result.position[-1, new] - planned) < 5.0


class _DirectLink:
    """No link layer at all: the followers know the leader's true state at once."""

    def __init__(self, *args):
        self.state = None

    def send(self, t, position, velocity, accel):
        self.state = (position, velocity, accel)

    def estimate(self, t):
        return (*self.state, 0.0)


def test_zero_delay_reproduces_the_run_without_link_layer_and_delay_costs_accuracy(monkeypatch):
    import swarmshape.sim.loop as simulation

    zero = simulate(resolve_scenario("exp1", SHORT + ["link.delay_s=0.0", "link.loss_probability=0.0"]))
    with monkeypatch.context() as patch:
        patch.setattr(simulation, "LeaderLink", _DirectLink)
        bypassed = simulate(resolve_scenario("exp1", SHORT))
    np.testing.assert_array_equal(bypassed.position, zero.position)
    np.testing.assert_array_equal(bypassed.slot_of, zero.slot_of)
    delayed = simulate(resolve_scenario("exp1", SHORT + ["link.delay_s=0.3", "link.loss_probability=0.2"]))
    error = lambda r: r.summary()["formation_error_after_assembly"]["mean_m"]  # noqa: E731
    assert error(delayed) > error(zero)


def test_link_extrapolates_last_heard_packet():
    rng = np.random.default_rng(0)
    link = LeaderLink(0.2, 0.0, rng, [0, 0, 0], [10, 0, 0], [0, 0, 0])
    link.send(1.0, np.array([10.0, 0, 0]), np.array([10.0, 0, 0]), np.zeros(3))
    position, *_ , age = link.estimate(1.1)  # not arrived yet: extrapolate the t = 0 state
    np.testing.assert_allclose(position, [11.0, 0, 0])
    assert age == pytest.approx(1.1)
    position, *_ , age = link.estimate(1.25)
    np.testing.assert_allclose(position, [12.5, 0, 0])
    assert age == pytest.approx(0.25)


def test_wind_moves_followers_off_their_slots():
    calm = simulate(resolve_scenario("exp1", SHORT))
    windy = simulate(resolve_scenario("exp1", SHORT + ["wind.constant_mps2=[2.0, 0.0, 0.0]", "wind.gust_mps2=1.0"]))
    error = lambda r: r.summary()["formation_error_after_assembly"]["mean_m"]  # noqa: E731
    assert error(windy) > error(calm)


def test_interrupted_run_leaves_parsable_summary(tmp_path):
    scenario = resolve_scenario("exp1", SHORT)

    def stop(done, total):
        if done > 3.0:
            raise KeyboardInterrupt

    with pytest.raises(SimulationError) as info:
        simulate(scenario, progress=stop)
    partial = info.value.partial
    assert info.value.interrupted and not partial.completed and 3.0 < partial.time[-1] < 5.0
    write_summary(partial.summary(), tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False and "interrupted" in summary["stop_reason"]


def test_non_finite_state_is_a_clear_error():
    position = np.zeros((3, 3))
    position[2, 1] = np.nan
    with pytest.raises(SimulationError, match="drone 2 became non-finite at t = 1.500 s"):
        _check_finite(position, np.zeros((3, 3)), 1.5)


def test_safe_transition_capt_valid_case_and_check_command(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "exp2", "--quiet", "--no-figures", "--out", str(out), "--set", "swarm.n_drones=40",
            "--set", "duration_s=30.0", "--set", "assignment.transition='safe'", "--set", "formation='lines'",
            "--set", "formations.grid={shape='grid', columns=6, spacing_m=30.0}",
            "--set", "events=[{at_s=5.0, formation='grid'}]", "--set", PAPER_VEHICLE[0]]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    switch = [t for t in summary["transitions"] if t["at_s"] == 5.0][0]
    assert switch["capt_precondition"] and switch["duration_s"] > 0
    assert summary["safety"]["checks"]["separation"] and summary["close_pairs"] == 0
    assert summary["phases"][-1]["assembled_s"] is not None
    capsys.readouterr()
    assert main(["check", str(out)]) == 0
    report = capsys.readouterr().out
    assert "verdict: PASS" in report and "separation" in report
    assert main(["check", str(tmp_path / "nothing")]) == 2


def test_safe_transition_through_the_leader_detours_and_keeps_everyone_apart():
    scenario = resolve_scenario("exp2", ["swarm.n_drones=40", "duration_s=35.0", "assignment.transition='safe'"]
                                + PAPER_VEHICLE)
    result = simulate(scenario)
    summary = result.summary()
    switch = [t for t in summary["transitions"] if t["at_s"] == 20.0][0]
    # circle around the leader -> lines behind it: the front followers' straight paths cross the
    # leader, so the plan lifts the swarm clear of it first; the proof then holds
    assert switch["route"] in ("lift", "expand-lift") and switch["legs"] >= 3
    assert switch["capt_precondition"] and switch["min_leader_clearance_m"] >= scenario.safety_distance_m
    assert summary["safety"]["checks"]["separation"] and summary["close_pairs"] == 0
    assert summary["phases"][-1]["assembled_s"] is not None


def _closest_on_references(plan, samples_per_leg=300):
    """Smallest distance between two drones, or a drone and the leader (origin), on the plan's references."""
    closest = math.inf
    times = [plan.start_s]
    for duration in plan.leg_durations_s:
        times.append(times[-1] + duration)
    for a, b in zip(times, times[1:]):
        for t in np.linspace(a, b, samples_per_leg):
            points = np.vstack([plan.reference(t)[0], np.zeros((1, 3))])
            closest = min(closest, float(pdist(points).min()))
    return closest


def _through_the_leader(rng, n, safety):
    """A circle around the leader to lines behind it: straight paths would cross the leader."""
    need = 2 * math.sqrt(2) * safety / 2
    starts = circle_formation(n, layers=int(rng.integers(1, 3)), radius_m=rng.uniform(3, 6) * need,
                              layer_spacing_m=need * rng.uniform(1.0, 2.0), radius_step_m=need * 2).offsets
    starts = starts * max(1.0, need / pdist(np.vstack([starts, np.zeros((1, 3))])).min())
    goals = lines_formation(n, spacing_m=need * rng.uniform(1.0, 2.0), line_spacing_m=need * rng.uniform(1.0, 2.0)).offsets
    return starts, goals


@pytest.mark.parametrize("seed", range(12))
def test_safe_plan_keeps_the_safety_distance_from_each_other_and_the_leader(seed):
    rng = np.random.default_rng(100 + seed)
    safety = 5.0
    n = int(rng.integers(6, 50))
    starts, goals = _through_the_leader(rng, n, safety)
    assert leader_clearance(starts, goals[assign(starts, goals, objective="sum_squared").slot_of]) < safety
    plan = plan_safe_transition(0.0, starts, goals, safety, max_accel_mps2=50.0)
    assert plan.precondition_holds and plan.route != "direct"
    assert _closest_on_references(plan) >= safety - 1e-9
    np.testing.assert_allclose(plan.goal_offsets, goals[plan.slot_of])
    accel = max(np.linalg.norm(plan.reference(t)[2], axis=1).max() for t in np.linspace(0, plan.duration_s, 200))
    assert accel <= 0.5 * 50.0 + 1e-9


def test_spares_park_above_the_formation_inside_the_proof():
    rng = np.random.default_rng(7)
    safety = 5.0
    starts, goals = _through_the_leader(rng, 30, safety)
    slots = goals[:22]  # 30 followers, 22 slots: 8 spares
    plan = plan_safe_transition(0.0, starts, slots, safety, max_accel_mps2=50.0)
    spares = plan.slot_of < 0
    assert spares.sum() == 8 and sorted(plan.slot_of[~spares].tolist()) == list(range(22))
    parked = plan.goal_offsets[spares]
    assert (parked[:, 2] >= slots[:, 2].max() + 1.1 * np.sqrt(2) * safety - 1e-9).all()  # above every slot
    assert pdist(parked).min() >= 1.1 * np.sqrt(2) * safety - 1e-9
    assert not np.isin(plan.goal_offsets[spares], slots).all(axis=1).any()  # nobody flies to a slot it does not hold
    assert plan.precondition_holds and _closest_on_references(plan) >= safety - 1e-9


def test_random_losses_follow_the_seed():
    overrides = SHORT + ["faults.loss_rate_per_s=0.01"]
    first = simulate(resolve_scenario("exp1", overrides)).faults
    again = simulate(resolve_scenario("exp1", overrides)).faults
    other = simulate(resolve_scenario("exp1", overrides + ["seed=7"])).faults
    lost = [i for f in first for i in f["lost"]]
    assert first == again and len(lost) >= 1  # 24 drones x 30 s x 0.01/s: ~7 expected
    assert [i for f in other for i in f["lost"]] != lost


def test_loss_with_slot_priorities_keeps_the_inner_slots_filled():
    scenario = resolve_scenario("exp1", SHORT + ["faults.losses=[{at_s=15.0, lose=[2, 5, 9]}]",
                                                 "faults.on_loss='priority'"])
    result = simulate(scenario)
    last = result.slot_of[-1]
    flying = np.nonzero(result.alive[-1])[0]
    followers = flying[flying != result.leader_id[-1]]
    # 21 followers left for 24 slots: exactly the 21 most important (first) slots are held
    assert sorted(last[followers].tolist()) == list(range(followers.size))
    assert result.summary()["faults"][0]["recovery_s"] is not None


def _inject_nan(monkeypatch, drone, at_s):
    """Make drone ``drone``'s position NaN in the state that the integrator returns for ``at_s``."""
    import swarmshape.sim.loop as simulation

    real_step = simulation.step

    def step(state, *args, **kwargs):
        new = real_step(state, *args, **kwargs)
        if abs(new.t - at_s) < 1e-9:
            new.position[drone] = np.nan
        return new

    monkeypatch.setattr(simulation, "step", step)


def test_non_finite_state_between_recordings_stops_with_the_true_drone_and_a_partial_result(monkeypatch, tmp_path,
                                                                                          capsys):
    # t = 0.35 s is a control step but not a recording step (record every 0.1 s)
    _inject_nan(monkeypatch, drone=7, at_s=0.35)
    scenario = resolve_scenario("exp1", SHORT)
    with pytest.raises(SimulationError, match=r"drone 7 became non-finite at t = 0.350 s") as info:
        simulate(scenario)
    partial = info.value.partial
    assert partial is not None and not partial.completed
    assert partial.time[-1] == pytest.approx(0.3) and np.isfinite(partial.position).all()
    out = tmp_path / "run"
    assert main(["run", "exp1", "--quiet", "--no-figures", "--out", str(out)] + [x for o in SHORT for x in ("--set", o)]) == 1
    assert "drone 7 became non-finite" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and "drone 7" in summary["stop_reason"]
    # the monitor sees the non-finite drone: separation cannot be shown, so it fails
    assert summary["safety"]["non_finite_position"] == {"at_s": pytest.approx(0.35), "drones": [7]}
    assert summary["safety"]["checks"]["separation"] is False and summary["safety"]["passed"] is False
