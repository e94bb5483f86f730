"""Scenario files, determinism, and the CLI end to end (bad configs included)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model import ScenarioError, builtin_scenarios, load_scenario, scenario_from_dict
from swarmshape.sim.loop import simulate

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILES = sorted((ROOT / "scenarios").glob("*.toml"))
SHORT = ["duration_s=1.0", "swarm.n_drones=12"]


def test_builtin_scenarios_exist():
    assert {p.name for p in builtin_scenarios().values()} <= {p.name for p in SCENARIO_FILES}


SMALLER = {"show16k.toml": ["swarm.n_drones=400", "formations.grid.columns=20"],
           "show25k.toml": ["swarm.n_drones=400", "formations.grid.columns=20"]}  # the full sizes are benchmarked


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.name)
def test_every_scenario_file_runs_a_few_steps(path):
    scenario = load_scenario(path, ["duration_s=0.5"] + SMALLER.get(path.name, []))
    result = simulate(scenario)
    frames = int(round(0.5 / scenario.record_period_s)) + 1
    assert result.position.shape == (frames, scenario.swarm.n_drones, 3)
    assert np.isfinite(result.position).all()
    summary = result.summary()
    assert summary["n_drones"] == scenario.swarm.n_drones
    assert summary["assignment_solves"] == int(round(0.5 / scenario.control_period_s)) + 1  # t = 0 included


def test_same_seed_identical_summary_and_trajectories(tmp_path):
    for run in ("a", "b"):
        assert main(["run", "exp2", "--out", str(tmp_path / run), "--quiet", "--no-figures",
                     "--set", "duration_s=2.0", "--set", "events=[{at_s=1.0, formation='lines'}]"]) == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    for summary in (a, b):
        summary.pop("wall_time_s"), summary.pop("assignment_solve_ms"), summary.pop("safety_filter_ms", None)
    assert a == b
    assert (tmp_path / "a" / "trajectories.csv").read_bytes() == (tmp_path / "b" / "trajectories.csv").read_bytes()
    c = tmp_path / "c"
    main(["run", "exp2", "--out", str(c), "--quiet", "--no-figures", "--set", "duration_s=2.0",
          "--set", "seed=9", "--set", "swarm.initial_spread_m=5.0"])
    assert (c / "trajectories.csv").read_bytes() != (tmp_path / "a" / "trajectories.csv").read_bytes()


def test_cli_end_to_end_writes_contract_with_the_librarys_numbers(tmp_path):
    from swarmshape.io import to_json
    from swarmshape.model import resolve_scenario

    out = tmp_path / "run"
    command = [sys.executable, "-m", "swarmshape.cli", "run", "exp1", "--out", str(out), "--quiet"] + \
              [x for s in SHORT for x in ("--set", s)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    for key in ["scenario", "seed", "n_drones", "duration_s", "dt_s", "control_period_s", "tolerance_m", "phases",
                "tracked_follower", "min_separation_m", "min_separation_at_s", "safety_distance_m", "close_pairs",
                "reassignments", "assignment_solve_ms", "total_path_length_m", "max_path_length_m",
                "max_thrust_n", "wall_time_s"]:
        assert key in summary
    # the same scenario through the library: every figure agrees to the last digit
    library = simulate(resolve_scenario("exp1", SHORT))
    expected = json.loads(to_json(library.summary()))
    for timing in ("wall_time_s", "assignment_solve_ms", "safety_filter_ms"):
        summary.pop(timing), expected.pop(timing)
    assert summary == expected
    saved = np.load(out / "trajectories.npz")
    np.testing.assert_array_equal(saved["position_m"], library.position)
    np.testing.assert_array_equal(saved["slot_of"], library.slot_of)
    assert summary["n_drones"] == 12 and summary["phases"][0]["formation"] == "v"
    assert set(summary["tracked_follower"]) == {"id", "initial_error_m", "convergence_s"}
    header = (out / "trajectories.csv").read_text().splitlines()[0]
    assert header == "time_s,drone,x_m,y_m,z_m,vx_mps,vy_mps,vz_mps,slot"
    rows = np.loadtxt(out / "trajectories.csv", delimiter=",", skiprows=1)
    assert rows.shape == (11 * 12, 9)
    np.testing.assert_allclose(rows[:, 2:5], library.position.reshape(-1, 3), atol=5e-4)  # %.3f
    for png in ("trajectories_xy.png", "trajectories_xz.png", "tracking_error.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    assert "min separation" in done.stdout


def test_drone_loss_scenario_loses_and_recovers():
    # exp3 as shipped up to shortly after its second loss (t = 35 s): 120 drones, both faults happen
    scenario = load_scenario(ROOT / "scenarios" / "exp3-drone-loss.toml", ["duration_s=40.0"])
    result = simulate(scenario)
    summary = result.summary()
    assert [f["at_s"] for f in summary["faults"]] == pytest.approx([25.0, 35.0])
    assert [len(f["lost"]) for f in summary["faults"]] == [10, 5]
    assert all(f["recovery_s"] is not None and 0 < f["recovery_s"] < 5.0 for f in summary["faults"])
    assert result.alive[-1].sum() == 120 - 15 and not result.alive[-1, [1, 2, 3, 17]].any()
    followers = np.nonzero(result.alive[-1])[0][1:]
    assert sorted(result.slot_of[-1, followers].tolist()) == list(range(104))  # formation re-made for 104


def test_leader_failover_scenario_promotes_and_recovers():
    scenario = load_scenario(ROOT / "scenarios" / "exp4-leader-failover.toml", ["duration_s=35.0"])
    result = simulate(scenario)
    faults = result.summary()["faults"]
    assert faults[0]["leader_lost"] and faults[0]["at_s"] == pytest.approx(25.0)
    assert faults[1]["new_leader"] >= 1 and faults[1]["at_s"] == pytest.approx(25.5)
    assert faults[0]["recovery_s"] is not None and 0.5 <= faults[0]["recovery_s"] < 10.0
    assert (result.leader_id[result.time > 25.6] == faults[1]["new_leader"]).all()
    assert not result.alive[-1, 0]


BAD = [
    (["--set", "vehicle.mass_kg=-1"], "vehicle.mass_kg"),
    (["--set", "dt_s=0"], "dt_s"),
    (["--set", "formations.v.spacing_m=nan"], "formations.v.spacing_m"),
    (["--set", "swarm.n_drones=1"], "swarm.n_drones"),
    (["--set", "swarm.n_drones='many'"], "swarm.n_drones"),
    (["--set", "vehicle.wings=2"], "vehicle.wings: unknown key"),
    (["--set", "formation='star'"], "formation"),
    (["--set", "control.law='pid'"], "control.law"),
    (["--set", "control_period_s=0.001"], "control_period_s"),
    (["--set", "tracked_follower=500"], "tracked_follower"),
    (["--set", "vehicle.max_tilt_deg=true"], "vehicle.max_tilt_deg: expected a number, got true"),  # not 1 deg
    (["--set", "formations.v.spacing_m=false"], "formations.v.spacing_m: expected a number, got false"),
]


@pytest.mark.parametrize("args,field", BAD, ids=[b[1] for b in BAD])
def test_bad_config_exit_2_one_line_naming_field(args, field, capsys, tmp_path):
    assert main(["run", "exp1", "--quiet", "--out", str(tmp_path)] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and all(line.startswith("swarmshape:") for line in err)
    assert any(field in line for line in err)
    assert "Traceback" not in "".join(err)


def test_bad_toml_and_missing_file(tmp_path, capsys):
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    assert main(["run", str(broken), "--quiet"]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "none.toml"), "--quiet"]) == 2
    assert "not a built-in scenario" in capsys.readouterr().err


def test_scenario_error_lists_every_problem():
    data = {"name": "x", "duration_s": -1, "formation": "v", "swarm": {"n_drones": 5},
            "leader": {"start_m": [0, 0, 0], "start_speed_mps": 1, "target_m": [1, 0, 0], "target_speed_mps": 1},
            "formations": {"v": {"shape": "v", "spacing_m": 0}}}
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data)
    fields = " ".join(info.value.problems)
    assert "duration_s" in fields and "formations.v.spacing_m" in fields


def test_csv_formation(tmp_path):
    csv = tmp_path / "offsets.csv"
    csv.write_text("x,y,z\n" + "\n".join(f"{-10.0 * k},0,0" for k in range(1, 12)) + "\n")
    scenario = load_scenario(ROOT / "scenarios" / "exp1-v-formation.toml",
                             SHORT + ["formations.v.shape='csv'", f"formations.v.path='{csv}'"])
    result = simulate(scenario)
    assert result.slot_of[-1, 1:].max() == 10
    empty = tmp_path / "empty.csv"
    empty.write_text("x,y,z\n")
    with pytest.raises(ScenarioError, match="formations.v.path"):
        simulate(load_scenario(ROOT / "scenarios" / "exp1-v-formation.toml",
                               SHORT + ["formations.v.shape='csv'", f"formations.v.path='{empty}'"]))


def _spare_scenario(tmp_path, extra):
    """41 drones, a 30-slot CSV grid trailing the leader (6 m apart): 10 spares."""
    csv = tmp_path / "grid.csv"
    csv.write_text("x,y,z\n" + "\n".join(f"{-10.0 - 8.0 * (k // 6)},{8.0 * (k % 6) - 20.0},0" for k in range(30)))
    return load_scenario(ROOT / "scenarios" / "exp1-v-formation.toml", [
        "swarm.n_drones=41", "duration_s=30.0", "swarm.initial_spread_m=40.0", "formations.v.shape='csv'",
        f"formations.v.path='{csv}'", "dynamics.thrust_cone=false"] + extra)  # the paper's 10 g vehicle


@pytest.mark.parametrize("transition", ["direct", "safe"])
def test_spare_drones_hold_and_fill_the_hole_after_a_loss(tmp_path, transition):
    scenario = _spare_scenario(tmp_path, [f"assignment.transition='{transition}'",
                                          "faults.losses=[{at_s=20.0, lose=[3, 4, 5]}]"])
    result = simulate(scenario)
    before, after = int(np.searchsorted(result.time, 19.9)), result.time.size - 1
    for frame, spares in ((before, 10), (after, 7)):
        held = result.slot_of[frame, 1:][result.alive[frame, 1:]]
        assert (held >= 0).sum() == 30 and sorted(held[held >= 0].tolist()) == list(range(30))
        assert (held < 0).sum() == spares
    summary = result.summary()
    assert summary["faults"][0]["recovery_s"] is not None  # every slot filled again within tolerance
    if transition == "safe":
        assert all(t["capt_precondition"] for t in summary["transitions"][1:])
        parked = result.slot_of[before, 1:] < 0
        assert (result.position[before, 1:][parked, 2] > result.position[before, 0, 2] + 5.0).all()  # above
        assert summary["close_pairs"] == 0


@pytest.mark.parametrize("overrides,expect_changes", [
    (["assignment.policy='on_change'"], False),
    (["assignment.hysteresis_m=1e9"], False),
    ([], True),
])
def test_assignment_policy_and_hysteresis_control_slot_changes(overrides, expect_changes):
    scenario = load_scenario(ROOT / "scenarios" / "exp1-v-formation.toml",
                             ["duration_s=3.0", "swarm.n_drones=30"] + overrides)
    result = simulate(scenario)
    assert (result.slot_changes.shape[0] > 0) == expect_changes
    # every follower always holds a distinct slot
    held = result.slot_of[:, 1:]
    assert (held >= 0).all() and all(np.unique(row).size == row.size for row in held)


def test_csv_in_scientific_notation_keeps_its_first_row(tmp_path):
    from swarmshape.model import read_points_csv

    path = tmp_path / "points.csv"
    np.savetxt(path, np.array([[1.5, -2.0, 3.0], [4.0, 5.0, 6.0]]), delimiter=",")  # "1.500000000000000000e+00,..."
    np.testing.assert_array_equal(read_points_csv(str(path), "f"), [[1.5, -2.0, 3.0], [4.0, 5.0, 6.0]])
    path.write_text("x,y,z\n1,2,3\n")
    np.testing.assert_array_equal(read_points_csv(str(path), "f"), [[1.0, 2.0, 3.0]])
