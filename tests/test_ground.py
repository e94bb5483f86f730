"""A ground: lost drones fall to it and rest there, and stay in the separation and altitude checks."""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model import GRAVITY_MPS2, load_scenario, resolve_scenario
from swarmshape.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
HOVER = ["leader.start_m=[0.0, 0.0, 60.0]", "leader.target_m=[0.0, 0.0, 60.0]", "leader.start_speed_mps=0.0",
         "leader.target_speed_mps=0.0", "swarm.initial='formation'", "swarm.initial_spread_m=0.0", "dt_s=0.01",
         "formations.v.layers=1", "faults.losses=[{at_s=1.0, lose=[2]}]"]


@pytest.mark.parametrize("ground, model", [(None, "point_mass"), (-20.0, "point_mass"), (-20.0, "quadrotor")])
def test_a_lost_drone_falls_to_the_ground_and_rests_there(ground, model):
    """Drone 2 is lost at t = 1 s hovering at z = 60 m: it falls freely (1/2 g t^2) until it
    touches the ground (stated, or z = 0 by default) and stays there, velocity 0, to the end."""
    stated = [] if ground is None else [f"world.ground_z_m={ground}"]
    result = simulate(resolve_scenario("exp1", ["swarm.n_drones=6", "duration_s=8.0", f"dynamics.model='{model}'"]
                                       + HOVER + stated))
    floor = 0.0 if ground is None else ground
    z, vz = np.asarray(result.position)[:, 2, 2], np.asarray(result.velocity)[:, 2, 2]
    start, climb = z[10], vz[10]  # t = 1.0 s, the moment of the loss
    landing = 1.0 + (climb + np.sqrt(climb**2 + 2 * GRAVITY_MPS2 * (start - floor))) / GRAVITY_MPS2
    falling = (result.time > 1.0) & (result.time < landing - 0.02)
    since = result.time[falling] - 1.0
    np.testing.assert_allclose(z[falling], start + climb * since - 0.5 * GRAVITY_MPS2 * since**2, atol=1e-6)
    down = result.time > landing + 0.02
    assert down.sum() > 25 and (z[down] == floor).all() and (vz[down] == 0.0).all()  # on the ground, at rest
    assert z.min() == floor  # never below it
    np.testing.assert_array_equal(np.asarray(result.position)[down, 2, :2], np.asarray(result.position)[down][:1, 2, :2]
                                  .repeat(down.sum(), axis=0))  # and it does not slide
    falling_report = result.safety["falling"]
    assert falling_report["ground_z_m"] == floor and falling_report["lost_drones"] == [2]
    assert falling_report["on_ground"] == 1
    assert result.safety["min_altitude"] == {"value_m": floor, "at_s": pytest.approx(landing, abs=0.011), "drone": 2}


def _stacked(tmp_path, extra=()):
    """A hovering leader at z = 100 m and two slots stacked 40 m apart: drone 1 above, drone 2 below."""
    csv = tmp_path / "stacked.csv"
    csv.write_text("x,y,z\n-30,0,20\n-30,0,-20\n")
    return ["--set", "swarm.n_drones=3", "--set", "duration_s=8.0", "--set", "swarm.initial='formation'",
            "--set", "swarm.initial_spread_m=0.0", "--set", "leader.start_m=[0.0, 0.0, 100.0]",
            "--set", "leader.target_m=[0.0, 0.0, 100.0]", "--set", "leader.start_speed_mps=0.0",
            "--set", "leader.target_speed_mps=0.0", "--set", "formations.v.shape='csv'",
            "--set", f"formations.v.path='{csv}'", "--set", "safety.min_altitude_m=10.0",
            "--set", "faults.losses=[{at_s=1.0, lose=[1]}]"] + list(extra)


def test_a_falling_drone_that_passes_a_flying_one_fails_the_report(tmp_path, capsys):
    out = tmp_path / "run"
    main(["run", "exp1", "--out", str(out), "--quiet", "--no-figures"] + _stacked(tmp_path))
    safety = json.loads((out / "summary.json").read_text())["safety"]
    assert not safety["passed"]  # (it said PASS: a lost drone was left out of every check)
    assert safety["min_separation_m"] > 5.0  # the flying drones stay apart ...
    falling = safety["falling"]
    assert falling["closest_pair"] == [1, 2] and falling["min_separation_m"] < 0.5  # ... but drone 1 falls through 2
    assert falling["close_pairs"] == 1 and falling["closest_pairs"][0]["drones"] == [1, 2]
    # while it falls (drone 2 climbs to the slot it left): after the loss, before it reaches the ground from 120 m
    assert 1.0 < falling["closest_pairs"][0]["min_at_s"] < 1.0 + np.sqrt(2 * 120.0 / GRAVITY_MPS2)
    # the wreck on the ground (z = 0) is below the altitude floor (10 m): the floor check sees it too
    assert safety["min_altitude"]["drone"] == 1 and safety["min_altitude"]["value_m"] == 0.0
    assert safety["checks"]["separation"] and not safety["checks"]["separation_falling"]
    assert not safety["checks"]["altitude_floor"] and not safety["passed"]
    capsys.readouterr()
    assert main(["check", str(out)]) == 1
    report = capsys.readouterr().out
    assert "verdict: FAIL" in report
    assert "separation_falling FAIL" in report and "drones [1, 2] (lost to flying)" in report
    assert "lost drones: 1, falling to the ground at z = 0 m, 1 on it at the end; within 5 m of a flying drone: 1" in report
    assert "altitude_floor     FAIL" in report


def test_experiment_3_states_its_ground_and_its_lost_drones_rest_on_it(tmp_path, capsys):
    """exp3: 15 followers lost at 25 s and 35 s fell to z = -8,390 m and were left out of the
    separation check (the report said PASS while one fell 1.0 m past a flying drone)."""
    scenario = load_scenario(ROOT / "scenarios" / "exp3-drone-loss.toml")
    assert scenario.world.ground_z_m == 0.0
    out = tmp_path / "exp3"
    main(["run", str(ROOT / "scenarios" / "exp3-drone-loss.toml"), "--out", str(out), "--quiet", "--no-figures",
          "--set", "safety.filter=none"])  # the monitor of falling drones, with nothing keeping flyers away
    table = capsys.readouterr().out  # the run's own table says what the check says (it showed only "pairs 0")
    assert re.search(r"lost drones closer than 5 m to flying ones +2 pairs \(closest 1\.0\d m\)", table)
    assert re.search(r"safety +FAIL: separation_falling", table)
    data = np.load(out / "trajectories.npz")
    lost = ~data["alive"][-1]
    assert lost.sum() == 15 and data["position_m"][..., 2].min() >= -1e-3  # flying drones dip by rounding only
    assert (data["position_m"][-1, lost, 2] == 0.0).all() and (data["velocity_mps"][-1, lost] == 0.0).all()
    safety = json.loads((out / "summary.json").read_text())["safety"]
    assert safety["falling"]["on_ground"] == 15 and safety["falling"]["min_separation_m"] < 5.0
    assert not safety["checks"]["separation_falling"] and not safety["passed"]
    from swarmshape.io import load_run
    from swarmshape.viz.viewer import quantisation

    low, step = quantisation(load_run(out))
    assert low[2] >= -1e-3  # the viewer's box ends at the ground, not 8 km below it
    assert main(["check", str(out)]) == 1
    assert "lost drones: 15, falling to the ground at z = 0 m, 15 on it at the end" in capsys.readouterr().out


def test_a_ground_above_the_leader_is_bad_input(tmp_path, capsys):
    assert main(["run", "exp1", "--out", str(tmp_path / "x"), "--quiet", "--set", "world.ground_z_m=10.0"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("swarmshape: exp1: world.ground_z_m: 10 m is above the leader's start or target")
    assert "\n" not in error
