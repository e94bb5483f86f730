""".skyc export and reading: the reference readers' rules, a round trip through our reader and through an
independent de Casteljau evaluation of the keypoints, light programs, and bad files refused in one line."""

import base64
import bisect
import json
import zipfile

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.io import load_run
from swarmshape.shows import SkybrushFormatError, decode_light_program, read_skyc, show_keyframe, write_skyc
from swarmshape.shows.skyc import fit_samples

ORANGE, WHITE = (255, 140, 0), (255, 255, 255)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("skyc") / "run"
    assert main(["run", "exp2", "--out", str(out), "--quiet", "--no-figures", "--set", "duration_s=6.0",
                 "--set", "swarm.n_drones=20", "--set", "events=[{at_s=2.0, formation='lines'}]"]) == 0
    return out


@pytest.fixture(scope="module")
def exported(run_dir, tmp_path_factory):
    path = tmp_path_factory.mktemp("skyc-out") / "show.skyc"
    assert main(["export", str(run_dir), "--format", "skyc", "--out", str(path)]) == 0
    with zipfile.ZipFile(path) as archive:
        return path, json.loads(archive.read("show.json"))


def casteljau(points, t):
    """The position at ``t`` of a Skybrush trajectory's ``points`` ([t, [x, y, z], [controls]]), written
    from the format's description: hold before the first and after the last keypoint, the Bézier
    parameter uniform in time between two keypoints, de Casteljau on [start, *controls, end]."""
    times = [p[0] for p in points]
    k = bisect.bisect_right(times, t)
    if k == 0:
        return np.array(points[0][1], float)
    if k == len(points):
        return np.array(points[-1][1], float)
    (t0, start, _), (t1, end, controls) = points[k - 1], points[k]
    u = (t - t0) / (t1 - t0)
    curve = [np.array(p, float) for p in [start, *controls, end]]
    while len(curve) > 1:
        curve = [(1 - u) * a + u * b for a, b in zip(curve, curve[1:])]
    return curve[0]


def test_skyc_follows_the_reference_readers_rules(exported):
    _, spec = exported
    assert spec["version"] == 1 and spec["environment"]["type"] == "outdoor"
    drones = spec["swarm"]["drones"]
    assert [d["settings"]["name"] for d in drones] == [f"drone_{i:03d}" for i in range(20)]
    for drone in drones:
        assert drone["type"] == "generic"
        trajectory = drone["settings"]["trajectory"]
        assert trajectory["version"] == 1 and "takeoffTime" not in trajectory
        points = trajectory["points"]
        assert all(len(p) == 3 and len(p[1]) == 3 and len(p[2]) <= 2 for p in points)
        assert points[0][2] == []  # no control points on the first keypoint
        assert all(len(c) == 3 for p in points for c in p[2])
        ms = np.array([p[0] for p in points]) * 1000
        np.testing.assert_allclose(ms, np.round(ms), atol=1e-6)  # whole milliseconds
        assert (np.diff(np.round(ms)) >= 1).all()  # strictly increasing
        assert drone["settings"]["home"] == points[0][1]
        values = np.array([v for p in points for v in [*p[1], *(x for c in p[2] for x in c)]]) * 1000
        np.testing.assert_allclose(values, np.round(values), atol=1e-6)  # millimetres


def test_round_trip_through_our_reader_and_an_independent_bezier_evaluation(run_dir, exported):
    path, spec = exported
    run = load_run(run_dir)
    show = read_skyc(path)
    independent = np.array([[casteljau(d["settings"]["trajectory"]["points"], t) for t in run.time]
                            for d in spec["swarm"]["drones"]])  # (N, T, 3)
    np.testing.assert_allclose(show.positions_at(run.time), independent, atol=1e-9)
    deviation = np.linalg.norm(independent - np.asarray(run.position).transpose(1, 0, 2), axis=2)
    assert deviation.max() <= 0.05  # the stated bound, at every recorded sample
    keypoints = sum(len(d["settings"]["trajectory"]["points"]) for d in spec["swarm"]["drones"])
    assert keypoints < run.n_frames * run.n_drones / 4  # fitted, not every sample
    assert any(p[2] for d in spec["swarm"]["drones"] for p in d["settings"]["trajectory"]["points"])  # curves
    mid = (run.time[10] + run.time[11]) / 2  # between samples the curve stays near the recorded path too
    between = np.array([casteljau(d["settings"]["trajectory"]["points"], mid) for d in spec["swarm"]["drones"]])
    recorded = (np.asarray(run.position[10]) + np.asarray(run.position[11])) / 2
    assert np.linalg.norm(between - recorded, axis=1).max() < 0.1


def test_tighter_deviation_means_more_keypoints_and_stays_within_it(run_dir, exported, tmp_path, capsys):
    path = tmp_path / "tight.skyc"
    assert main(["export", str(run_dir), "--format", "skyc", "--out", str(path), "--max-deviation", "0.01"]) == 0
    assert "limit 1 cm" in capsys.readouterr().out
    tight, loose = read_skyc(path), read_skyc(exported[0])
    assert tight.n_keypoints > loose.n_keypoints
    run = load_run(run_dir)
    error = np.linalg.norm(tight.positions_at(run.time) - np.asarray(run.position).transpose(1, 0, 2), axis=2)
    assert error.max() <= 0.01


def test_fit_samples_without_velocities_round_trips_within_the_deviation(tmp_path):
    """A circle of 20 m at 4 m/s sampled at 4 fps (velocities from the samples): fewer keypoints than
    samples, every sample within 5 cm of the curves as an independent evaluation of the file reads them."""
    t = np.arange(0, 20.001, 0.25)
    circle = np.stack([20 * np.cos(0.2 * t), 20 * np.sin(0.2 * t), 30 + 0 * t], axis=1)
    show, measured = fit_samples(["ring"], [t], [circle])
    assert measured <= 0.05 and show.n_keypoints < t.size / 3
    times, positions, controls = show.keypoints(0)
    assert np.isnan(controls[0]).all() and np.isfinite(controls[1:]).all()  # curves, none on the first keypoint
    path = write_skyc(show, tmp_path / "ring.skyc")
    with zipfile.ZipFile(path) as archive:
        points = json.loads(archive.read("show.json"))["swarm"]["drones"][0]["settings"]["trajectory"]["points"]
    independent = np.array([casteljau(points, x) for x in t])
    assert np.linalg.norm(independent - circle, axis=1).max() <= 0.05
    with pytest.raises(ValueError, match="max_deviation_m"):
        fit_samples(["ring"], [t], [circle], max_deviation_m=0.0)


def test_role_colours_are_light_programs(exported):
    _, spec = exported
    drones = spec["swarm"]["drones"]
    leader = decode_light_program(drones[0]["settings"]["lights"]["data"])
    follower = decode_light_program(drones[5]["settings"]["lights"]["data"])
    assert leader == [(0.0, ORANGE)] and follower == [(0.0, WHITE)]
    raw = base64.b64decode(drones[5]["settings"]["lights"]["data"])
    assert raw == bytes([0x04, *WHITE, 0xAC, 0x02, 0x00])  # set colour, hold 300 ticks of 20 ms (6 s), end
    assert all(d["settings"]["lights"]["version"] == 1 for d in drones)


def _skyc(path, spec, extra=None):
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("show.json", spec if isinstance(spec, str) else json.dumps(spec))
        for name, value in (extra or {}).items():
            archive.writestr(name, json.dumps(value))
    return path


def _spec(points, **trajectory):
    return {"version": 1, "swarm": {"drones": [{"type": "generic", "settings": {
        "name": "Drone 1", "trajectory": {"version": 1, "points": points, **trajectory}}}]}}


def test_hand_written_skyc_quadratic_takeoff_time_and_refs(tmp_path):
    points = [[0, [0, 0, 0], []], [2, [4, 0, 0], [[2, 2, 0]]], [3, [4, 0, 1]]]  # quadratic; controls left out
    spec = _spec({"$ref": "./drones/one.json"})
    spec["swarm"]["drones"][0]["settings"]["trajectory"] = {"$ref": "./drones/one.json#"}
    path = _skyc(tmp_path / "hand.skyc", spec, {"drones/one.json": {"version": 1, "points": points,
                                                                    "takeoffTime": 10}})
    show = read_skyc(path)
    assert show.names == ("Drone 1",)
    np.testing.assert_allclose(show.time_s, [10, 12, 13])
    np.testing.assert_allclose(show.positions_at([11.0])[0, 0], casteljau(points, 1.0))  # (2, 1, 0)
    np.testing.assert_allclose(show.positions_at([11.0])[0, 0], [2, 1, 0])
    np.testing.assert_allclose(show.positions_at([5.0, 99.0])[0], [[0, 0, 0], [4, 0, 1]])  # holds
    out = tmp_path / "slots.csv"
    assert main(["import-skybrush", str(path), "--out", str(out), "--at", "11"]) == 0
    np.testing.assert_allclose(np.loadtxt(out, delimiter=",", skiprows=1), [2, 1, 0])
    np.testing.assert_allclose(show_keyframe(path), [[0, 0, 0]])


BAD = {
    "no version": ({"swarm": {"drones": []}}, "no version number"),
    "version 2": ({"version": 2, "swarm": {"drones": []}}, "show version must be 1"),
    "no drones": ({"version": 1, "swarm": {"drones": []}}, "contains no drones"),
    "trajectory version": (_spec([[0, [0, 0, 0], []]]) | {"swarm": {"drones": [{"settings": {
        "trajectory": {"version": 0, "points": [[0, [0, 0, 0], []]]}}}]}}, "trajectory version must be 1"),
    "controls on the first keypoint": (_spec([[0, [0, 0, 0], [[1, 1, 1]]], [1, [1, 0, 0], []]]),
                                       "first keypoint must have no control points"),
    "three control points": (_spec([[0, [0, 0, 0], []], [1, [1, 0, 0], [[0, 1, 0], [1, 1, 0], [1, 2, 0]]]]),
                             "3 control points"),
    "time going back": (_spec([[0, [0, 0, 0], []], [2, [1, 0, 0], []], [1, [2, 0, 0], []]]), "time goes back"),
    "time standing still": (_spec([[0, [0, 0, 0], []], [1, [1, 0, 0], []], [1.0004, [2, 0, 0], []]]),
                            "time stands still"),
    "two coordinates": (_spec([[0, [0, 0, 0], []], [1, [1, 0], []]]), "keypoint 2: position must be [x, y, z]"),
    "a string coordinate": (_spec([[0, [0, "1", 0], []]]), "keypoint 1: position must be [x, y, z]"),
    "NaN": ('{"version": 1, "swarm": {"drones": [{"settings": {"trajectory": {"version": 1, '
            '"points": [[0, [0, NaN, 0], []]]}}}]}}', "not three finite numbers"),
    "infinite time": ('{"version": 1, "swarm": {"drones": [{"settings": {"trajectory": {"version": 1, '
                      '"points": [[Infinity, [0, 0, 0], []]]}}}]}}', "finite numbers"),
    "not JSON": ("{version: 1", "not valid JSON"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_skyc_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, case):
    spec, message = BAD[case]
    path = _skyc(tmp_path / "bad.skyc", spec)
    with pytest.raises(SkybrushFormatError, match=message.replace("[", r"\[").replace("]", r"\]")):
        read_skyc(path)
    out = tmp_path / "slots.csv"
    assert main(["import-skybrush", str(path), "--out", str(out)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("swarmshape: import-skybrush: ") and message in error and "\n" not in error
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["bad.skyc"]
    assert main(["check-show", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_a_zip_without_show_json_and_a_file_that_is_not_a_zip(tmp_path, capsys):
    with zipfile.ZipFile(tmp_path / "empty.skyc", "w") as archive:
        archive.writestr("readme.txt", "hello")
    with pytest.raises(SkybrushFormatError, match="no show.json inside"):
        read_skyc(tmp_path / "empty.skyc")
    (tmp_path / "text.skyc").write_text("not a zip")
    with pytest.raises(SkybrushFormatError, match="not a ZIP file"):
        read_skyc(tmp_path / "text.skyc")
    assert main(["check-show", str(tmp_path / "text.skyc")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_export_refuses_bad_arguments_and_unreadable_runs_without_writing(run_dir, tmp_path, capsys):
    out = tmp_path / "x.skyc"
    assert main(["export", str(run_dir), "--format", "skyc", "--out", str(out), "--max-deviation", "0.001"]) == 2
    assert "--max-deviation" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "nowhere"), "--format", "skyc", "--out", str(out)]) == 2
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_check_show_reads_a_run_folder_and_its_skyc_alike(run_dir, exported, capsys):
    """Experiment 2 flies at 5 km: both forms break the 150 m ceiling for every drone; exit 1."""
    assert main(["check-show", str(run_dir)]) == 1
    from_run = capsys.readouterr().out
    assert main(["check-show", str(exported[0])]) == 1
    from_skyc = capsys.readouterr().out
    for text in (from_run, from_skyc):
        assert "altitude: 20 drones at or above 150 m: drone_" in text and "FAIL" in text


def test_sample_tangents_are_numpys_gradient_per_drone():
    from swarmshape.shows.keyframes import sample_tangents

    rng = np.random.default_rng(3)
    counts = rng.integers(1, 9, 200)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    times = np.concatenate([np.cumsum(rng.uniform(0.05, 1.0, c)) for c in counts])
    positions = rng.normal(0, 20, (offsets[-1], 3))
    expected = np.concatenate([np.gradient(positions[a:b], times[a:b], axis=0) if b - a > 1 else np.zeros((1, 3))
                               for a, b in zip(offsets[:-1], offsets[1:])])
    np.testing.assert_array_equal(sample_tangents(offsets, times, positions), expected)
    tangents32 = sample_tangents(offsets, times, positions.astype(np.float32))
    assert tangents32.dtype == np.float32
    np.testing.assert_allclose(tangents32, expected, rtol=1e-5, atol=1e-4)
