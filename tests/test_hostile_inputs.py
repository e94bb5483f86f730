"""Hostile inputs (issue 33): shows with coordinates and times beyond the stated bounds, drones read twice
under one name, formations of repeated points: one line and exit 2, quickly, before any check allocates
by them."""

import json
import time
import zipfile

import pytest

from swarmshape.cli import main
from swarmshape.shows import ShowFormatError, make_show
from swarmshape.shows.keyframes import MAX_COORDINATE_M, MAX_SHOW_S


def _zip(path, members):
    with zipfile.ZipFile(path, "w") as archive:
        for name, rows in members.items():
            archive.writestr(name, "Time_msec,X,Y,Z,R,G,B\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("rows,message", [
    (["0,0,0,10,255,255,255", "1000000000000,0,0,10,255,255,255"], "beyond 86400 s (24 h)"),  # 10^12 ms: 24 GB once
    (["0,1e308,0,10,255,255,255", "1000,0,0,10,255,255,255"], "beyond 1e+06 m of the origin"),  # a false PASS once
    (["0,1e20,0,10,255,255,255", "1000,0,0,10,255,255,255"], "beyond 1e+06 m of the origin"),
    (["0,2e38,0,10,255,255,255", "1000,0,0,10,255,255,255"], "beyond 1e+06 m of the origin"),  # hung the pair pass
])
def test_a_csv_show_beyond_the_bounds_is_one_line_exit_2(tmp_path, capsys, rows, message):
    path = _zip(tmp_path / "show.zip", {"drone_000.csv": rows, "drone_001.csv": ["0,20,0,10,255,255,255"]})
    began = time.monotonic()
    assert main(["check-show", str(path)]) == 2
    assert time.monotonic() - began < 60
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "drone_000" in err[0]


def test_two_drones_of_one_name_are_refused_not_merged(tmp_path, capsys):
    """a/drone_000.csv and b/drone_000.csv: one drone was lost and the show said PASS."""
    path = _zip(tmp_path / "show.zip", {"a/drone_000.csv": ["0,0,0,10,255,255,255"],
                                         "b/drone_000.csv": ["0,1,0,10,255,255,255"]})
    assert main(["check-show", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drone_000" in err[0] and ("more than once" in err[0] or "twice" in err[0])


def test_a_skyc_keypoint_far_in_time_is_refused(tmp_path, capsys):
    """A .skyc keypoint at t = 10^9 s allocated 12.4 GiB."""
    show = {"version": 1, "swarm": {"drones": [{"type": "generic", "settings": {"name": "A", "trajectory": {
        "version": 1, "points": [[0, [0, 0, 10], []], [1e9, [0, 0, 10], []]]}}}]}}
    path = tmp_path / "far.skyc"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("show.json", json.dumps(show))
    assert main(["check-show", str(path)]) == 2
    assert "beyond 86400 s" in capsys.readouterr().err


def test_the_library_says_the_same():
    with pytest.raises(ShowFormatError, match="beyond 1e\\+06 m"):
        make_show(["A"], [[0.0, 1.0]], [[[0, 0, 0], [MAX_COORDINATE_M * 1.5, 0, 0]]])
    with pytest.raises(ShowFormatError, match="beyond 86400 s"):
        make_show(["A"], [[0.0, MAX_SHOW_S + 1]], [[[0, 0, 0], [0, 0, 0]]])
    with pytest.raises(ShowFormatError, match="distinct"):
        make_show(["A", "A"], [[0.0], [0.0]], [[[0, 0, 0]], [[1, 0, 0]]])
    edge = make_show(["A"], [[0.0, MAX_SHOW_S]], [[[0, 0, 0], [MAX_COORDINATE_M, 0, 0]]])
    assert edge.n_drones == 1  # the bounds themselves are allowed


def test_a_csv_formation_of_repeated_points_is_refused(tmp_path, capsys):
    """Two slots in one place sent two drones to one point (the server already refused a repeated point)."""
    points = tmp_path / "slots.csv"
    points.write_text("x,y,z\n0,0,0\n10,0,0\n0,0,0\n")
    assert main(["run", "--set", "formations.v.shape='csv'", "--set", f"formations.v.path='{points}'",
                 "--quiet", "--no-figures", "--out", str(tmp_path / "run")]) == 2
    err = [line for line in capsys.readouterr().err.strip().splitlines() if ": note: " not in line]
    assert len(err) == 1 and "formations.v.path" in err[0] and "[0.0, 0.0, 0.0] (row 1) is there 2 times" in err[0]
    assert not (tmp_path / "run").exists()


def test_a_swarm_beyond_the_bound_is_one_line_not_an_allocation(capsys):
    """swarm.n_drones = 10^11 asked the allocator for 2.18 TiB and died in a traceback."""
    assert main(["run", "--set", "swarm.n_drones=100000000000", "--quiet", "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["swarmshape: exp1: swarm.n_drones: Input should be less than or equal to 100000"]


def test_a_key_file_that_never_ends_is_refused(capsys):
    """--api-key-file /dev/zero read forever (a device has no size to check first)."""
    began = time.monotonic()
    assert main(["serve", "--api-key-file", "/dev/zero"]) == 2
    assert time.monotonic() - began < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["swarmshape: serve: --api-key-file: /dev/zero: larger than 1048576 bytes; not a key file"]


@pytest.mark.parametrize("kind", ["csv", "skyc"])
def test_a_member_that_inflates_past_the_bound_is_refused_while_read(tmp_path, capsys, monkeypatch, kind):
    """A zip member is read in blocks and refused past the bound (here lowered to 1 MiB: the real one is
    512 MiB), whatever size the archive states."""
    from swarmshape.shows import skybrush

    monkeypatch.setattr(skybrush, "MAX_MEMBER_BYTES", 1 << 20)
    path = tmp_path / ("bomb.zip" if kind == "csv" else "bomb.skyc")
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        name = "drone_000.csv" if kind == "csv" else "show.json"
        archive.writestr(name, b" " * (3 << 20))  # 3 MiB of blanks: a few KB compressed
    assert path.stat().st_size < 20_000
    assert main(["check-show", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{name} inflates to more than 1048576 bytes; not read" in err[0]
