"""check-show: Skybrush's checks in continuous time — near misses between samples, the Bézier curves of a .skyc,
per-drone limits, drone names in the findings, exit codes 0/1/2, and bad input refused in one line."""

import json
import zipfile

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.shows import (STUDIO_LIMITS, ShowFormatError, ShowLimits, check_show, load_show, make_show,
                              sampled_misses, show_from_frames)
from swarmshape.shows.pair_check import pair_pass
from swarmshape.shows.show_check import check_windows

T = np.round(np.arange(0, 2.001, 0.25), 3)  # keyframes at 4 fps


def write_csv_show(path, tracks):
    """Skybrush Studio's zipped CSV: one ``NAME.csv`` per drone, ``Time_msec,X,Y,Z,R,G,B``."""
    with zipfile.ZipFile(path, "w") as archive:
        for name, (times, positions) in tracks.items():
            rows = [f"{round(t * 1000)},{x:.3f},{y:.3f},{z:.3f},255,255,255" for t, (x, y, z) in zip(times, positions)]
            archive.writestr(f"{name}.csv", "Time_msec,X,Y,Z,R,G,B\n" + "\n".join(rows) + "\n")
    return path


def crossing(offset_m=2.7):
    """Alpha and Bravo fly head-on at 8 m/s, ``offset_m`` apart sideways, closest at t = 1.1 s: mid-interval
    between the keyframes at 1.0 and 1.25 s and 0.1 s from the 5 Hz samples at 1.0 and 1.2 s, where they are
    3.14 m apart. Charlie hovers far away."""
    alpha = np.stack([8 * (T - 1.1), np.zeros_like(T), np.full_like(T, 50.0)], axis=1)
    bravo = np.stack([-8 * (T - 1.1), np.full_like(T, offset_m), np.full_like(T, 50.0)], axis=1)
    charlie = np.tile([200.0, 0.0, 60.0], (T.size, 1))
    return {"Alpha": (T, alpha), "Bravo": (T, bravo), "Charlie": (T, charlie)}


def test_a_near_miss_between_samples_is_caught_named_and_timed(tmp_path, capsys):
    path = write_csv_show(tmp_path / "crossing.zip", crossing())
    assert main(["check-show", str(path)]) == 1
    out = capsys.readouterr().out
    assert "proximity: 1 pairs of drones (2 drones) closer than 3 m: Alpha & Bravo 2.700 m at 1.100 s" in out
    assert "FAIL: proximity (1)" in out
    show = load_show(path)
    result = check_show(show)
    (pair,) = result.violation("proximity").drones
    assert [show.names[i] for i in pair] == ["Alpha", "Bravo"]
    assert result.violation("proximity").values[0] == pytest.approx(2.7, abs=1e-9)
    assert result.violation("proximity").times[0] == pytest.approx(1.1, abs=1e-9)
    keyframes = show.positions_at(T)
    assert np.linalg.norm(keyframes[0] - keyframes[1], axis=1).min() > 3  # invisible at the keyframes
    assert sampled_misses(show, result, 5.0) == {"proximity": (1, 1)}  # and to a 5 Hz check
    assert main(["check-show", str(path), "--min-distance", "2.5"]) == 0
    assert "PASS" in capsys.readouterr().out


def test_a_near_miss_inside_a_bezier_segment(tmp_path):
    """Alpha's cubic bulges towards Bravo: the keypoints and the chord stay 6.5 m away, the curve comes within 2 m."""
    spec = {"version": 1, "swarm": {"drones": [
        {"settings": {"name": "Alpha", "trajectory": {"version": 1, "points": [
            [0, [0, 0, 50], []], [2, [10, 0, 50], [[3, 6, 50], [7, 6, 50]]]]}}},
        {"settings": {"name": "Bravo", "trajectory": {"version": 1, "points": [[0, [5, 6.5, 50], []]]}}}]}}
    path = tmp_path / "curve.skyc"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("show.json", json.dumps(spec))
    result = check_show(load_show(path))
    u = np.linspace(0, 1, 20001)[:, None]
    p0, p1, p2, p3 = (np.array(p, float) for p in ([0, 0, 50], [3, 6, 50], [7, 6, 50], [10, 0, 50]))
    curve = (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u ** 2 * p2 + u ** 3 * p3
    dense = np.linalg.norm(curve - [5, 6.5, 50], axis=1)
    proximity = result.violation("proximity")
    assert proximity.count == 1
    assert dense.min() - 1e-3 <= proximity.values[0] <= dense.min() + 1e-9  # within 1 mm, never above the truth
    assert proximity.times[0] == pytest.approx(2 * u[np.argmin(dense), 0], abs=2e-3)
    assert proximity.values[0] == pytest.approx(2.0, abs=1e-3)


def test_per_drone_limits_in_continuous_time(tmp_path, capsys):
    """One drone per limit: Fast (12 m/s sideways), Climb (3 m/s up), Drop (2.5 m/s down), Jolt (0 -> 4 m/s in one
    keyframe: 16 m/s²), High (150.01 m at the 0.25 s keyframe only, below 150 m at the 5 Hz samples), Low (sideways at
    1 m)."""
    z = np.full_like(T, 50.0)
    still = lambda x, y: np.stack([np.full_like(T, x), np.full_like(T, y), z], axis=1)  # noqa: E731
    tracks = {
        "Fast": np.stack([12 * T, np.zeros_like(T), z], axis=1),
        "Climb": np.stack([np.full_like(T, 100.0), np.zeros_like(T), 50 + 3 * T], axis=1),
        "Drop": np.stack([np.full_like(T, 200.0), np.zeros_like(T), 50 - 2.5 * T], axis=1),
        "Jolt": np.stack([300 + 4 * np.maximum(T - 1.0, 0), np.zeros_like(T), z], axis=1),
        "High": np.stack([np.full_like(T, 400.0), np.zeros_like(T), 150.01 - 0.4 * np.minimum(abs(T - 0.25), 0.25)],
                         axis=1),
        "Low": np.stack([500 + 0.5 * T, np.zeros_like(T), np.full_like(T, 1.0)], axis=1),
        "Calm": still(600.0, 0.0),
    }
    path = write_csv_show(tmp_path / "limits.zip", {name: (T, p) for name, p in tracks.items()})
    assert main(["check-show", str(path)]) == 1
    out = capsys.readouterr().out
    for line in ("velocity_xy: 1 drones faster horizontally than 10 m/s: Fast 12.000 m/s",
                 "velocity_z_up: 1 drones faster upwards than 2 m/s: Climb 3.000 m/s",
                 "velocity_z_down: 1 drones faster downwards than 2 m/s: Drop 2.500 m/s",
                 "acceleration: 1 drones accelerating harder than 4 m/s²: Jolt 16.000 m/s² at 1.000 s",
                 "altitude: 1 drones at or above 150 m: High 150.010 m at 0.250 s",
                 "floor: 1 drones moving sideways below the minimum navigation altitude of 2.5 m: Low 1.000 m"):
        assert line in out
    show = load_show(path)
    result = check_show(show)
    assert "Calm" not in out and {v.kind for v in result.violations} == {
        "velocity_xy", "velocity_z_up", "velocity_z_down", "acceleration", "altitude", "floor"}
    missed = sampled_misses(show, result, 5.0)
    assert missed["altitude"] == (1, 1) and missed["velocity_xy"] == (0, 1)
    assert main(["check-show", str(path), "--max-velocity-xy", "13", "--max-velocity-z", "2.6",
                 "--max-velocity-z-up", "3.5", "--max-acceleration", "20", "--max-altitude", "152",
                 "--min-nav-altitude", "0.5"]) == 0


def test_bezier_speed_and_acceleration_are_the_curves_not_the_chords():
    """A cubic from rest to rest over 2 s, 4 m: peak speed 3 m/s at the middle (chord: 2), acceleration 6 m/s² at the ends."""
    controls = np.full((2, 2, 3), np.nan)
    controls[1] = [[0, 0, 50], [4, 0, 50]]
    show = make_show(["Ease"], [[0.0, 2.0]], [[[0, 0, 50], [4, 0, 50]]], [controls])
    result = check_show(show, ShowLimits(max_velocity_xy_mps=2.5, max_acceleration_mps2=5.0))
    assert result.violation("velocity_xy").values[0] == pytest.approx(3.0, abs=1e-9)
    assert result.violation("velocity_xy").times[0] == pytest.approx(1.0, abs=1e-6)
    assert result.violation("acceleration").values[0] == pytest.approx(6.0, abs=1e-9)


def test_distances_below_the_minimum_navigation_altitude_count_only_with_proximity_all(tmp_path, capsys):
    ground = {"A": (T[:2], np.array([[0, 0, 0.0], [0, 0, 0.0]])), "B": (T[:2], np.array([[2, 0, 0.0], [2, 0, 0.0]]))}
    path = write_csv_show(tmp_path / "ground.zip", ground)
    assert main(["check-show", str(path)]) == 0
    assert main(["check-show", str(path), "--proximity-all"]) == 1
    assert "A & B 2.000 m" in capsys.readouterr().out


def test_validation_settings_of_a_skyc_replace_the_defaults(tmp_path, capsys):
    tracks = crossing()
    drones = [{"settings": {"name": name, "trajectory": {"version": 1, "points": [
        [float(t), [float(v) for v in p], []] for t, p in zip(times, positions)]}}} for name, (times, positions) in
        tracks.items()]
    path = tmp_path / "set.skyc"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("show.json", json.dumps({"version": 1, "settings": {"validation": {"minDistance": 2.5}},
                                                  "swarm": {"drones": drones}}))
    assert main(["check-show", str(path)]) == 0
    assert main(["check-show", str(path), "--min-distance", "3"]) == 1
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("show.json", json.dumps({"version": 1, "settings": {"validation": {"minDistance": -1}},
                                                  "swarm": {"drones": drones}}))
    assert main(["check-show", str(path)]) == 2
    assert "settings.validation: min_distance_m: must be positive" in capsys.readouterr().err
    assert STUDIO_LIMITS.min_distance_m == 3.0 and STUDIO_LIMITS.max_velocity_xy_mps == 10.0
    assert (STUDIO_LIMITS.max_velocity_z_mps, STUDIO_LIMITS.up_mps, STUDIO_LIMITS.max_acceleration_mps2,
            STUDIO_LIMITS.max_altitude_m, STUDIO_LIMITS.min_nav_altitude_m) == (2.0, 2.0, 4.0, 150.0, 2.5)


def test_the_grid_finds_every_pair_a_brute_force_finds():
    """300 drones wandering in a 40 m box, keyframes at 4 fps: the pairs under 3 m and their closest distances
    equal an all-pairs closed-form check of the same straight segments."""
    rng = np.random.default_rng(7)
    frames = np.cumsum(rng.normal(0, 0.6, (24, 300, 3)), axis=0) + rng.uniform(0, 40, (1, 300, 3)) + [0, 0, 10]
    times = np.arange(24) * 0.25
    show = show_from_frames([f"d{i}" for i in range(300)], times, frames)
    rows, _ = pair_pass(*show.arrays(), times, 3.0, -np.inf, 1e-3)
    i, j = np.triu_indices(300, 1)
    r0, r1 = frames[:-1, j] - frames[:-1, i], frames[1:, j] - frames[1:, i]  # (S, P, 3)
    motion = r1 - r0
    s = np.clip(-(r0 * motion).sum(-1) / np.maximum((motion * motion).sum(-1), 1e-300), 0, 1)
    brute = np.linalg.norm(r0 + s[..., None] * motion, axis=-1).min(axis=0)
    expected = {(a, b): d for a, b, d in zip(i, j, brute) if d < 3 - 1e-6}
    found = {(int(a), int(b)): d for a, b, d in rows[:, :3]}
    assert len(expected) > 20 and set(found) == set(expected)
    np.testing.assert_allclose([found[k] for k in expected], list(expected.values()), atol=1e-9)


@pytest.mark.parametrize("threads", [1, 2])
def test_the_curve_pass_in_blocks_of_windows_is_one_pass(threads):
    """The pair pass over Bézier curves runs in blocks of windows on threads, each with its own record:
    merged, the pairs, their smallest distances and times, their bounds, the order they were found and
    the closest approach are bit for bit those of one pass over every window; and candidates from a
    grid over four windows give what each window's own grid gives."""
    import numba

    from swarmshape.shows.pair_check import _general, _new_store
    from swarmshape.shows.show_check import check_windows
    from swarmshape.shows.skyc import fit_samples

    rng = np.random.default_rng(11)
    times = np.arange(41) * 0.25
    frames = np.cumsum(rng.normal(0, 0.5, (41, 120, 3)), axis=0) + rng.uniform(0, 25, (1, 120, 3)) + [0, 0, 10]
    show, _ = fit_samples([f"d{i}" for i in range(120)], [times] * 120, list(frames.transpose(1, 0, 2)))
    assert show.curved
    windows = check_windows(show)
    index, rows, count = _new_store()
    closest = np.array([np.inf, -1.0, -1.0, 0.0])
    rows, count = _general(*show.arrays(), windows, 3.0, -np.inf, 1e-3, 4, index, rows, count, closest)
    previous = numba.get_num_threads()
    numba.set_num_threads(threads)
    try:
        blocked, blocked_closest = pair_pass(*show.arrays(), windows, 3.0, -np.inf, 1e-3)
    finally:
        numba.set_num_threads(previous)
    assert windows.size > 16 and count > 30  # pairs found in several blocks
    np.testing.assert_array_equal(blocked, rows[:count])
    np.testing.assert_array_equal(blocked_closest, closest)
    for floor in (-np.inf, 14.0):  # candidates from each window's own grid: the same pairs, in the same order
        one, one_closest = pair_pass(*show.arrays(), windows, 3.0, floor, 1e-3, group=1)
        four, four_closest = pair_pass(*show.arrays(), windows, 3.0, floor, 1e-3, group=4)
        np.testing.assert_array_equal(one, four)
        np.testing.assert_array_equal(one_closest, four_closest)


@pytest.mark.parametrize("group", [1, 4])
def test_two_drones_d_apart_to_the_last_bit_share_a_grid_cell_whatever_its_size(group):
    """A and B hover ``fl(x + d) - x`` apart (x just under 15 m); C flies far away, which sets the
    grid's cell size. The grid must still pair A and B (the box test accepts them): the closest
    approach is theirs, for any grouping of windows."""
    x = np.nextafter(15.0, 0.0)
    t = np.arange(0.0, 65.0)
    show = make_show(["A", "B", "C"], [[0.0, 64.0], [0.0, 64.0], t],
                     [[[x, 0, 10], [x, 0, 10]], [[x + 2.0, 0, 10], [x + 2.0, 0, 10]],
                      np.c_[1000 + 12 * t, np.zeros_like(t), np.full_like(t, 10)]])
    rows, closest = pair_pass(*show.arrays(), check_windows(show), 2.0, -np.inf, 1e-3, group=group)
    assert rows.shape[0] == 0 and closest[1:3].tolist() == [0.0, 1.0]
    assert closest[0] == pytest.approx(2.0, abs=1e-12)
    with pytest.raises(ValueError, match="group and frames_per_block: must be positive"):
        pair_pass(*show.arrays(), check_windows(show), 2.0, -np.inf, 1e-3, group=0)


@pytest.mark.parametrize("case", ["unknown file", "no drones", "unequal lengths", "NaN", "inf", "time going back",
                                  "row not numbers"])
def test_bad_input_is_one_line_exit_2_and_no_report_written(tmp_path, capsys, case):
    path = tmp_path / "show.zip"
    rows = {"NaN": "0,1,2,3\n250,nan,2,3\n", "inf": "0,1,2,3\n250,1,inf,3\n", "time going back": "0,1,2,3\n500,1,2,3\n"
            "250,1,2,3\n", "row not numbers": "0,1,2,3\n250,1,two,3\n", "unequal lengths": "0,1,2,3\n250,1,2\n"}
    expected = {"unknown file": "no such file", "no drones": "holds no .csv file",
                "NaN": "Drone 1: row 3: '250,nan,2,3': time and position must be finite numbers",
                "inf": "Drone 1: row 3: '250,1,inf,3': time and position must be finite numbers",
                "time going back": "Drone 1: row 4: '250,1,2,3': time goes back (500 ms -> 250 ms)",
                "row not numbers": "Drone 1: row 3: '250,1,two,3': could not convert string to float",
                "unequal lengths": "Drone 1: row 3: '250,1,2': expected time, x, y, z"}[case]
    if case == "no drones":
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("readme.txt", "nothing")
    elif case != "unknown file":
        with zipfile.ZipFile(path, "w") as archive:
            archive.writestr("Drone 1.csv", "Time_msec,X,Y,Z\n" + rows[case])
    report = tmp_path / "report.json"
    assert main(["check-show", str(path), "--report", str(report)]) == 2
    error = capsys.readouterr().err
    assert error.startswith("swarmshape: check-show: ") and error.count("\n") == 1 and expected in error
    assert not report.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_library_refuses_unequal_lengths_no_drones_and_time_going_back():
    with pytest.raises(ShowFormatError, match="drone 'a': 3 times but positions of shape"):
        make_show(["a"], [[0, 1, 2]], [[[0, 0, 0], [1, 0, 0]]])
    with pytest.raises(ShowFormatError, match="the show has no drones"):
        make_show([], [], [])
    with pytest.raises(ShowFormatError, match="drone 'b': keypoint 2: time goes back"):
        make_show(["a", "b"], [[0, 1], [0, -1]], [[[0, 0, 0]] * 2, [[0, 0, 0]] * 2])
    with pytest.raises(ValueError, match="min_distance_m: must be positive"):
        ShowLimits(min_distance_m=0)


def test_report_json_and_option_errors(tmp_path, capsys):
    path = write_csv_show(tmp_path / "crossing.zip", crossing())
    report = tmp_path / "report.json"
    assert main(["check-show", str(path), "--report", str(report), "--list", "0"]) == 1
    data = json.loads(report.read_text())
    assert data["passed"] is False and data["violations"][0]["worst"][0]["drones"] == ["Alpha", "Bravo"]
    assert "proximity: 1 pairs of drones (2 drones) closer than 3 m (none listed)\n" in capsys.readouterr().out
    assert main(["check-show", str(path), "--min-distance", "-1"]) == 2
    error = capsys.readouterr().err
    assert error == "swarmshape: check-show: --min-distance: must be positive, got -1.0\n"
