"""Exports (Skybrush CSV, Crazyswarm2 polynomials, tables) and the Skybrush import."""

import zipfile

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.shows.crazyflie import HEADER, Poly7Fit, evaluate, fit_poly7
from swarmshape.shows.skybrush import SKYBRUSH_HEADER, SkybrushFormatError, read_skybrush, skybrush_keyframe
from swarmshape.io.runs import load_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("exports") / "run"
    assert main(["run", "exp2", "--out", str(out), "--quiet", "--no-figures", "--set", "duration_s=6.0",
                 "--set", "swarm.n_drones=20", "--set", "events=[{at_s=2.0, formation='lines'}]"]) == 0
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


def test_crazyswarm2_export_scales_into_a_room(run_dir, tmp_path):
    out = tmp_path / "cf"
    assert main(["export", str(run_dir), "--format", "crazyswarm2", "--out", str(out), "--scale", "0.002",
                 "--origin", "0,0,0.3", "--max-deviation", "0.02"]) == 0
    files = sorted(out.glob("cf_*.csv"))
    assert len(files) == 20
    rows = np.loadtxt(files[5], delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[1] == 33 and files[5].read_text().splitlines()[0] == HEADER
    fit = Poly7Fit(rows[:, 0], rows[:, 1:25].reshape(-1, 3, 8), 0.0)
    run = load_run(run_dir)
    scaled = evaluate(fit, run.time - run.time[0])
    assert np.ptp(scaled[:, 2]) < 10 and scaled[:, 2].min() >= 0.3 - 0.02  # room-sized, above the floor
    reference = np.asarray(run.position[:, 5])
    ratio = np.ptp(scaled, axis=0) / np.maximum(np.ptp(reference, axis=0), 1e-9)
    np.testing.assert_allclose(ratio[np.ptp(reference, axis=0) > 1], 0.002, rtol=0.05)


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
