"""Exports (Skybrush CSV, Crazyswarm2 polynomials, tables) and the Skybrush import."""

import re
import zipfile

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model import GRAVITY_MPS2
from swarmshape.shows.crazyflie import (HEADER, Poly7Fit, derivative_peaks, derivative_samples, evaluate, fit_poly7,
                                        piece_grid)
from swarmshape.shows.crazyswarm2 import (CRAZYFLIE_LIMITS, CrazyflieLimitError, CrazyflieLimits, check_flights,
                                          export_crazyswarm2)
from swarmshape.shows.skybrush import SKYBRUSH_HEADER, SkybrushFormatError, read_skybrush, skybrush_keyframe
from swarmshape.io.runs import load_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("exports") / "run"
    assert main(["run", "exp2", "--out", str(out), "--quiet", "--no-figures", "--set", "duration_s=6.0",
                 "--set", "swarm.n_drones=20", "--set", "events=[{at_s=2.0, formation='lines'}]",
                 # the run these tests' figures were measured on (before the filter, the paper's comparison)
                 "--set", "safety.filter=none", "--set", "assignment.compare=paper"]) == 0
    return out


@pytest.mark.parametrize("target", ["show.zip", "show_folder"])
def test_skybrush_export_round_trips_positions_and_times(run_dir, tmp_path, target):
    assert main(["export", str(run_dir), "--format", "skybrush", "--out", str(tmp_path / target)]) == 0
    show = read_skybrush(tmp_path / target)
    run = load_run(run_dir)
    assert list(show) == [f"drone_{i:03d}" for i in range(20)]
    for i, (times, positions, colours) in enumerate(show.values()):
        np.testing.assert_allclose(times, np.round(run.time * 1000) / 1000)
        np.testing.assert_allclose(positions, run.position[:, i], atol=5e-4 + 1e-9)  # 3 decimals, as Skybrush writes
        assert tuple(colours[0]) == ((255, 140, 0) if i == 0 else (255, 255, 255))
    slots = skybrush_keyframe(tmp_path / target, at_s=3.05)  # between two samples: linear, as Skybrush plays it
    expected = (run.position[30] + run.position[31]) / 2
    np.testing.assert_allclose(slots, expected, atol=1e-3)


def test_hand_written_skybrush_show_in_the_documented_layout(tmp_path):
    """Skybrush Studio's importer: one CSV per drone in a zip, an optional Time_msec header row,
    time in ms, x y z in m, colour columns optional (white)."""
    path = tmp_path / "hand.zip"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("Drone 2.csv", "Time_msec,X,Y,Z,R,G,B\n0,1.0,2.0,3.0,255,0,0\n1000,1.0,2.0,5.0,0,255,0\n")
        archive.writestr("Drone 10.csv", "0,-1.5,0.0,2.0\n1000,-1.5,0.0,4.0\n")
    show = read_skybrush(path)
    assert list(show) == ["Drone 2", "Drone 10"]  # natural order
    times, positions, colours = show["Drone 2"]
    np.testing.assert_allclose(times, [0.0, 1.0])
    np.testing.assert_allclose(positions[1], [1.0, 2.0, 5.0])
    assert colours.tolist() == [[255, 0, 0], [0, 255, 0]]
    assert show["Drone 10"][2].tolist() == [[255, 255, 255]] * 2
    np.testing.assert_allclose(skybrush_keyframe(path, at_s=0.5), [[1.0, 2.0, 4.0], [-1.5, 0.0, 3.0]])
    out = tmp_path / "slots.csv"
    assert main(["import-skybrush", str(path), "--out", str(out)]) == 0
    np.testing.assert_allclose(np.loadtxt(out, delimiter=",", skiprows=1), [[1.0, 2.0, 3.0], [-1.5, 0.0, 2.0]])
    assert SKYBRUSH_HEADER == "Time_msec,X,Y,Z,R,G,B"


def test_bad_skybrush_input_is_one_line_naming_file_and_row(tmp_path, capsys):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "d1.csv").write_text("Time_msec,X,Y,Z\n0,1,2,3\n100,1,two,3\n")
    with pytest.raises(SkybrushFormatError, match="d1: row 3"):
        read_skybrush(folder)
    assert main(["import-skybrush", str(folder), "--out", str(tmp_path / "s.csv")]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("swarmshape: import-skybrush: d1: row 3") and "\n" not in error
    assert main(["import-skybrush", str(tmp_path / "missing.zip"), "--out", str(tmp_path / "s.csv")]) == 2


def test_crazyflie_fit_stays_within_the_deviation_and_joins_smoothly():
    t = np.arange(0, 12.01, 0.1)
    position = np.stack([np.sin(t), np.cos(0.7 * t) * 2, 0.5 + 0.1 * t], axis=1)
    velocity = np.stack([np.cos(t), -1.4 * np.sin(0.7 * t), np.full_like(t, 0.1)], axis=1)
    fit = fit_poly7(t, position, velocity, max_deviation_m=0.01)
    assert fit.max_deviation_m <= 0.01
    assert fit.durations.sum() == pytest.approx(12.0)
    fine = np.linspace(0, 12, 2401)
    truth = np.stack([np.sin(fine), np.cos(0.7 * fine) * 2, 0.5 + 0.1 * fine], axis=1)
    assert np.linalg.norm(evaluate(fit, fine) - truth, axis=1).max() <= 0.011
    joins = np.cumsum(fit.durations)[:-1]
    for join in joins:  # position and velocity continuous where pieces meet
        before, after = evaluate(fit, [join - 1e-6]), evaluate(fit, [join + 1e-6])
        np.testing.assert_allclose(before, after, atol=1e-5)
        slope_before = (evaluate(fit, [join - 1e-6]) - evaluate(fit, [join - 2e-6])) / 1e-6
        slope_after = (evaluate(fit, [join + 2e-6]) - evaluate(fit, [join + 1e-6])) / 1e-6
        np.testing.assert_allclose(slope_before, slope_after, atol=1e-3)
    with pytest.raises(ValueError, match="time_s"):
        fit_poly7([0.0, 0.0], position[:2], velocity[:2])


def test_hand_written_polynomial_row_evaluates_as_the_crazyflie_would():
    """One piece of 2 s: x = 1 + 2t, y = t^2, z = 0.5 + t^7 / 128 (coefficients of t^0..t^7)."""
    coefficients = np.zeros((1, 3, 8))
    coefficients[0, 0, :2] = [1.0, 2.0]
    coefficients[0, 1, 2] = 1.0
    coefficients[0, 2, 0], coefficients[0, 2, 7] = 0.5, 1 / 128
    fit = Poly7Fit(np.array([2.0]), coefficients, 0.0)
    np.testing.assert_allclose(evaluate(fit, [0.0, 2.0]), [[1.0, 0.0, 0.5], [5.0, 4.0, 1.5]])
    row = fit.rows()[0]
    assert row.size == 33 and row[0] == 2.0 and row[1:3].tolist() == [1.0, 2.0] and row[24] == 1 / 128
    assert HEADER.split(",")[:3] == ["Duration", "x^0", "x^1"] and HEADER.split(",")[-1] == "yaw^7"


def _room_reference(run):
    """The run's floor centre (x, y of the bounding box's centre, its lowest z), every position and slot."""
    points = np.concatenate([np.asarray(run.position).reshape(-1, 3), np.asarray(run.slot_position).reshape(-1, 3)])
    points = points[np.isfinite(points).all(axis=1)]
    low, high = points.min(axis=0), points.max(axis=0)
    return np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]])


def _read_fit(path):
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return Poly7Fit(rows[:, 0], rows[:, 1:25].reshape(-1, 3, 8), 0.0)


def _written_peaks(files, points=4001):
    """``M[k]``: the largest norm of the k-th derivative (k = 0..7) of the written polynomials (every
    piece of every file, evaluated densely with numpy's own polynomial code), and the largest tilt
    (deg) of their acceleration from vertical."""
    from numpy.polynomial import polynomial

    peaks, tilt = np.zeros(8), 0.0
    for path in files:
        for row in np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2):
            tau = np.linspace(0.0, row[0], points)
            axes = row[1:25].reshape(3, 8)
            for k in range(8):
                values = np.stack([polynomial.polyval(tau, polynomial.polyder(c, k)) for c in axes], axis=1)
                peaks[k] = max(peaks[k], float(np.linalg.norm(values, axis=1).max()))
                if k == 2:
                    tilt = max(tilt, float(np.degrees(np.arctan2(np.hypot(values[:, 0], values[:, 1]),
                                                                 values[:, 2] + GRAVITY_MPS2)).max()))
    return peaks, tilt


def _assert_certified(check, files, sample_spacing_s):
    """What the export guarantees of its check: each figure bounds the written polynomials' own
    peak from above (never under-reports), and by no more than the chord bound over its grid
    (``GRID_PER_SAMPLE`` points per recorded interval, step h): ``M1 + M3 h²/8 + M5 h⁴/64 + M7 h⁶/512``
    for speed, ``M2 + M4 h²/8 + M6 h⁴/64`` for acceleration, the tilt within
    ``asin((M4 + M6 h²/8) h²/8 / (g - M2))``."""
    from swarmshape.shows.crazyswarm2 import GRID_PER_SAMPLE

    peaks, tilt = _written_peaks(files)
    h2 = (sample_spacing_s / GRID_PER_SAMPLE) ** 2 / 8
    speed_slack = (peaks[3] + (peaks[5] + peaks[7] * h2) * h2) * h2
    accel_slack = (peaks[4] + peaks[6] * h2) * h2
    tilt_slack = np.degrees(np.arcsin(accel_slack / (GRAVITY_MPS2 - peaks[2])))
    close = 1e-9  # the dense grid's and the check's grid's own rounding
    assert peaks[1] * (1 - close) <= check.speed.value <= (peaks[1] + speed_slack) * (1 + close)
    assert peaks[2] * (1 - close) <= check.acceleration.value <= (peaks[2] + accel_slack) * (1 + close)
    assert tilt * (1 - close) <= check.tilt.value <= (tilt + tilt_slack) * (1 + close)
    return peaks, tilt


def test_crazyswarm2_export_scales_into_a_room(run_dir, tmp_path):
    out = tmp_path / "cf"
    assert main(["export", str(run_dir), "--format", "crazyswarm2", "--out", str(out), "--scale", "0.002",
                 "--origin", "0,0,0.3", "--max-deviation", "0.02", "--force"]) == 0  # 1:500 collides: forced
    files = sorted(out.glob("cf_*.csv"))
    assert len(files) == 20
    rows = np.loadtxt(files[5], delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[1] == 33 and files[5].read_text().splitlines()[0] == HEADER
    run = load_run(run_dir)
    reference = _room_reference(run)
    for drone in (0, 5, 19):  # every sample within the deviation of origin + scale (p - floor centre)
        scaled = evaluate(_read_fit(files[drone]), run.time - run.time[0])
        expected = np.array([0.0, 0.0, 0.3]) + 0.002 * (np.asarray(run.position[:, drone]) - reference)
        assert np.linalg.norm(scaled - expected, axis=1).max() <= 0.02 + 1e-9
    scaled = evaluate(_read_fit(files[5]), run.time - run.time[0])
    assert scaled[:, 2].min() >= 0.3 - 0.02  # above the floor
    # the extent scales by 1:500 on every axis, to within the deviation at both ends
    np.testing.assert_allclose(np.ptp(scaled, axis=0), 0.002 * np.ptp(np.asarray(run.position[:, 5]), axis=0),
                               rtol=0, atol=2 * 0.02)


def test_crazyswarm2_refuses_exp2_at_1_to_1000_naming_the_collision(run_dir, tmp_path, capsys):
    """The issue's example: Experiment 2 keeps its closest approach scaled by 1:1000, a certain
    collision for Crazyflies; nothing is written unless --force."""
    out = tmp_path / "cf"
    arguments = ["export", str(run_dir), "--format", "crazyswarm2", "--out", str(out), "--scale", "0.001",
                 "--origin", "0,0,0.5"]
    assert main(arguments) == 1
    error = capsys.readouterr().err
    assert error.startswith("swarmshape: export: nothing written:") and "--force" in error
    collision = [line.strip() for line in error.splitlines() if line.strip().startswith("collision:")]
    assert len(collision) == 1
    assert re.match(r"collision: \d+ pairs of drones; drones \d+ and \d+ at \d+\.\d\d s \(\d[\d.]* (mm|cm) apart, "
                    r"their ellipsoids need \d[\d.]* (cm|m)\)", collision[0]), collision[0]
    assert "scaled show: closest approach " in error  # its figure: the library test below
    assert not out.exists()  # nothing half-written
    assert main(arguments + ["--force"]) == 0
    printed = capsys.readouterr().out
    assert len(list(out.glob("cf_*.csv"))) == 20 and "written with --force, although it breaks collision" in printed


def test_crazyswarm2_library_gives_the_cli_report_and_the_closest_approach_of_the_run(run_dir, tmp_path, capsys):
    run = load_run(run_dir)
    with pytest.raises(CrazyflieLimitError) as refused:
        export_crazyswarm2(run, tmp_path / "lib", scale=0.001, origin=(0, 0, 0.5), max_deviation_m=0.05)
    report = refused.value.report
    assert not report.written and not (tmp_path / "lib").exists()
    check = report.check
    assert [v.kind for v in check.violations] == ["collision"] and not check.flyable
    assert check.closest.clearance < 0.5 and check.closest.required_m >= 0.6
    assert check.violations[0].worst[0].drones == check.closest.drones
    # with round ellipsoids the metric is the distance: the simulation's own closest approach (its
    # 10 ms steps), scaled, is what the polynomials reach, to within their deviation
    with pytest.raises(CrazyflieLimitError) as round_refused:
        export_crazyswarm2(run, tmp_path / "lib", scale=0.001, origin=(0, 0, 0.5),
                           limits=CrazyflieLimits(ellipsoid_radii_m=(0.3, 0.3, 0.3)))
    closest = round_refused.value.report.check.closest
    assert closest.required_m == pytest.approx(0.6)
    assert abs(closest.distance_m - 0.001 * run.summary["min_separation_m"]) <= 2 * report.max_deviation_m
    assert abs(closest.time_s - run.summary["min_separation_at_s"]) <= 0.05
    capsys.readouterr()
    assert main(["export", str(run_dir), "--format", "crazyswarm2", "--out", str(tmp_path / "lib"), "--scale", "0.001",
                 "--origin", "0,0,0.5"]) == 1
    assert [line.strip() for line in capsys.readouterr().err.splitlines()[1:]] == (
        [v.describe() for v in check.violations] + report.lines()[1:])  # the refusal, as the library has it
    forced = export_crazyswarm2(run, tmp_path / "lib", scale=0.001, origin=(0, 0, 0.5), force=True)
    assert forced.written and forced.check == check and len(list((tmp_path / "lib").glob("cf_*.csv"))) == 20
    peaks, _ = _assert_certified(check, sorted((tmp_path / "lib").glob("cf_*.csv")), float(np.diff(run.time).min()))
    # the polynomials' fastest point is the run's, scaled (the fit follows its samples to 0.07 mm here)
    assert peaks[1] == pytest.approx(0.001 * np.linalg.norm(np.asarray(run.velocity), axis=2).max(), rel=1e-4)
    assert main(["export", str(run_dir), "--format", "crazyswarm2", "--out", str(tmp_path / "cli"), "--scale", "0.001",
                 "--origin", "0,0,0.5", "--force"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert printed[1:3] == forced.lines()[1:3] and printed[0] == forced.lines()[0].replace("/lib", "/cli")
    assert printed[3] == "written with --force, although it breaks " + check.violations[0].describe()
    for name in ("cf_000.csv", "cf_013.csv"):
        assert (tmp_path / "lib" / name).read_text() == (tmp_path / "cli" / name).read_text()


def _write_run(path, time, position, velocity):
    """A run folder in the layout swarmshape run writes (summary.json, trajectories.npz)."""
    import json

    path.mkdir()
    (path / "summary.json").write_text(json.dumps({"scenario": "hand-written"}))
    n_frames, n_drones = position.shape[:2]
    np.savez(path / "trajectories.npz", time_s=time, position_m=position, velocity_mps=velocity,
             slot_position_m=position, slot_of=np.tile(np.arange(n_drones), (n_frames, 1)),
             alive=np.ones((n_frames, n_drones), bool), leader_id=np.zeros(n_frames, int),
             formation_index=np.zeros(n_frames, int), formation_names=np.array(["grid"]))


def _slow_grid_run(path):
    """Nine drones on a 4 m grid at 20 m, the whole grid circling 4 m round at 1.6 m/s for 10 s."""
    time = np.arange(0, 10.001, 0.1)
    grid = np.stack(np.meshgrid([-4.0, 0.0, 4.0], [-4.0, 0.0, 4.0], [20.0]), axis=-1).reshape(-1, 3)
    angle = 0.4 * time
    centre = np.stack([4 * np.cos(angle), 4 * np.sin(angle), np.zeros_like(time)], axis=1)
    drift = np.stack([-1.6 * np.sin(angle), 1.6 * np.cos(angle), np.zeros_like(time)], axis=1)
    _write_run(path, time, grid[None] + centre[:, None], np.repeat(drift[:, None], 9, axis=1))


def test_crazyswarm2_writes_a_slow_well_spaced_show_and_reports_its_margins(tmp_path, capsys):
    _slow_grid_run(tmp_path / "run")
    out = tmp_path / "cf"
    arguments = ["export", str(tmp_path / "run"), "--format", "crazyswarm2", "--out", str(out), "--scale", "0.25",
                 "--origin", "0,0,0.5", "--max-deviation", "0.01"]
    assert main(arguments) == 0  # 1 m apart (ellipsoids need 0.6 m), 0.4 m/s, 0.16 m/s²
    printed = capsys.readouterr().out
    assert len(list(out.glob("cf_*.csv"))) == 9 and "breaks" not in printed
    report = export_crazyswarm2(load_run(tmp_path / "run"), tmp_path / "again", scale=0.25, origin=(0, 0, 0.5),
                                max_deviation_m=0.01)
    check = report.check
    assert check.flyable and report.lines()[2] in printed
    assert report.max_deviation_m <= 0.01
    # the grid keeps its shape: 1 m apart (4 m at 1:4) to within the deviation of both drones
    assert check.closest.distance_m == pytest.approx(1.0, abs=2 * 0.01) and check.closest.required_m == pytest.approx(0.6)
    peaks, tilt = _assert_certified(check, sorted((tmp_path / "again").glob("cf_*.csv")), 0.1)
    # and the circle flown is the run's, scaled: 1 m round at 0.4 rad/s -> 0.4 m/s, 0.16 m/s², atan(0.16 / g)
    # (the fit follows it to 1e-7 m; its derivatives to 1e-4)
    assert peaks[1] == pytest.approx(0.4, rel=1e-4) and peaks[2] == pytest.approx(0.16, rel=1e-4)
    assert tilt == pytest.approx(np.degrees(np.arctan(0.16 / GRAVITY_MPS2)), rel=1e-4)
    assert main(arguments + ["--max-speed", "0.3", "--ellipsoid", "0.6,0.6,1"]) == 1  # the same show, stricter
    lines = [line.strip() for line in capsys.readouterr().err.splitlines()]
    assert any(line.startswith("collision: 12 pairs of drones;") and "need 1.2 m" in line for line in lines)
    assert any(line.startswith("speed: 9 drones over 0.3 m/s; drone ") for line in lines)


def test_check_finds_a_collision_between_two_samples():
    """Two drones cross at t = 2.5 s, mid-way between samples 1 s apart: 0.64 m apart at every
    sample (more than the 0.6 m their ellipsoids need side by side), together at the crossing."""
    time = np.arange(0.0, 5.001, 1.0)
    along = -2.25 + 0.9 * time
    first = np.stack([along, np.zeros_like(time), np.ones_like(time)], axis=1)
    second = np.stack([np.zeros_like(time), along, np.ones_like(time)], axis=1)
    fits = [fit_poly7(time, first, np.tile([0.9, 0, 0], (6, 1))), fit_poly7(time, second, np.tile([0, 0.9, 0], (6, 1)))]
    assert np.linalg.norm(first - second, axis=1).min() > 0.6  # clear at every sample
    check = check_flights([3, 7], [0.0, 0.0], fits, time)
    assert check.closest.drones == (3, 7) and check.closest.time_s == pytest.approx(2.5, abs=1e-6)
    assert check.closest.distance_m < 1e-6
    assert [v.kind for v in check.violations] == ["collision"] and check.violations[0].worst[0].drones == (3, 7)
    above = fit_poly7(time, second + [0, 0, 2.0], np.tile([0, 0.9, 0], (6, 1)))
    apart = check_flights([3, 7], [0.0, 0.0], [fits[0], above], time)
    assert apart.flyable and apart.closest.required_m == pytest.approx(1.8, rel=1e-6)  # 2 m above: clear


def test_check_reports_speed_acceleration_and_tilt_of_a_hand_written_polynomial():
    """x = 1.5 t² for 1 s: speed up to 3 m/s, acceleration 3 m/s², tilt atan(3 / g) = 17.0°."""
    coefficients = np.zeros((1, 3, 8))
    coefficients[0, 0, 2], coefficients[0, 2, 0] = 1.5, 1.0
    fit = Poly7Fit(np.array([1.0]), coefficients, 0.0)
    limits = CrazyflieLimits(max_speed_mps=5.0, max_acceleration_mps2=4.0, max_tilt_deg=15.0)
    check = check_flights([4], [2.0], [fit], np.arange(0.0, 4.01, 0.1), limits)
    assert check.closest is None
    assert check.speed.value == pytest.approx(3.0, rel=1e-9) and check.speed.time_s == pytest.approx(3.0)
    assert check.acceleration.value == pytest.approx(3.0, rel=1e-9)
    assert check.tilt.value == pytest.approx(np.degrees(np.arctan2(3.0, GRAVITY_MPS2)), rel=1e-6)
    [tilt] = check.violations
    assert tilt.kind == "tilt" and tilt.count == 1
    assert tilt.describe().startswith("tilt: 1 drone over 15°; drone 4 at ")
    with pytest.raises(ValueError, match="max_tilt_deg"):
        CrazyflieLimits(max_tilt_deg=90.0)
    assert CRAZYFLIE_LIMITS.ellipsoid_radii_m == (0.3, 0.3, 0.9) and CRAZYFLIE_LIMITS.max_speed_mps == 1.0


def test_derivative_peaks_bound_the_polynomial_between_grid_points():
    t = np.arange(0, 12.01, 0.1)
    position = np.stack([np.sin(t), np.cos(0.7 * t) * 2, 0.5 + 0.1 * t], axis=1)
    velocity = np.stack([np.cos(t), -1.4 * np.sin(0.7 * t), np.full_like(t, 0.1)], axis=1)
    fit = fit_poly7(t, position, velocity, max_deviation_m=0.01)
    coarse, fine = piece_grid(fit, 0.5), piece_grid(fit, 1e-3)
    for order, (sampled, bound, at) in derivative_peaks(fit, coarse, orders=(1, 2)).items():
        dense = np.maximum.reduceat(np.linalg.norm(derivative_samples(fit, fine, order), axis=1), fine.starts)
        assert (sampled <= dense + 1e-12).all() and (dense <= bound).all()  # sampled <= truth <= bound
        assert (bound <= 1.25 * dense).all()  # and not loose
        np.testing.assert_allclose(np.linalg.norm(derivative_samples(fit, coarse, order)[at], axis=1), sampled)


@pytest.mark.parametrize("args, field", [(["--scale", "0"], "--scale"), (["--origin", "1,2"], "--origin"),
                                         (["--max-deviation", "-1"], "--max-deviation")])
def test_export_bad_arguments_exit_2(run_dir, tmp_path, capsys, args, field):
    assert main(["export", str(run_dir), "--format", "crazyswarm2", "--out", str(tmp_path / "x")] + args) == 2
    assert capsys.readouterr().err.startswith(f"swarmshape: export: {field}")


def test_table_exports_match_the_run(run_dir, tmp_path):
    import pyarrow.parquet as pq

    assert main(["export", str(run_dir), "--format", "parquet", "--out", str(tmp_path / "t.parquet")]) == 0
    assert main(["export", str(run_dir), "--format", "csv", "--out", str(tmp_path / "t.csv")]) == 0
    run = load_run(run_dir)
    table = pq.read_table(tmp_path / "t.parquet").to_pydict()
    assert len(table["x_m"]) == run.n_frames * 20
    csv = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(csv[:, 2:5], np.asarray(run.position).reshape(-1, 3), atol=5e-4 + 1e-9)
    np.testing.assert_allclose(table["z_m"], np.asarray(run.position)[:, :, 2].reshape(-1), rtol=1e-6)


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_animate_writes_a_video_with_one_frame_per_step_of_the_chosen_speed(run_dir, tmp_path, suffix):
    out = tmp_path / f"run{suffix}"
    assert main(["animate", str(run_dir), "--out", str(out), "--fps", "5", "--speed", "2", "--quiet"]) == 0
    data = out.read_bytes()
    if suffix == ".gif":
        from PIL import Image

        with Image.open(out) as image:
            assert image.n_frames == 16  # 6 s at 2x and 5 frames per second, t = 0 included
            assert image.size[0] > 600
    else:
        assert data[4:8] == b"ftyp" and len(data) > 10_000


def test_animate_rejects_a_bad_output_name(run_dir, tmp_path, capsys):
    assert main(["animate", str(run_dir), "--out", str(tmp_path / "run.avi"), "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("swarmshape: animate: --out: run.avi")


def test_check_of_a_show_too_packed_to_list_every_pair_still_refuses(monkeypatch):
    from swarmshape.shows import crazyflie_check

    monkeypatch.setattr(crazyflie_check, "MAX_CANDIDATES", 3)
    time = np.arange(0.0, 2.01, 0.5)
    fits = [fit_poly7(time, np.tile([0.1 * k, 0.0, 1.0], (5, 1)), np.zeros((5, 3))) for k in range(4)]
    check = check_flights(np.arange(4), np.zeros(4), fits, time)  # 6 pairs, all 10-30 cm apart
    [collision] = check.violations
    assert collision.kind == "collision" and not collision.complete and not check.flyable
    assert "too many to check" in collision.describe() and "closest approach not checked" in check.describe()
