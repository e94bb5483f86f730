"""`swarmshape serve` called as Skybrush Studio for Blender calls it, and the planning library."""

import gzip
import json
import math
import socket
import threading
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.model.formations import grid_formation, sphere_formation
from swarmshape.shows.planning import match_points, plan_transition, transition_clearance
from swarmshape.serve.app import MAX_POINTS, create_app


@pytest.fixture(scope="module")
def server():
    import uvicorn

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    instance = uvicorn.Server(uvicorn.Config(create_app(), host="127.0.0.1", port=port, log_level="error"))
    thread = threading.Thread(target=instance.run, daemon=True)
    thread.start()
    deadline = time.time() + 30
    while not instance.started and time.time() < deadline:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}/api/v1/"
    instance.should_exit = True
    thread.join(10)


def call(root, path, data=None, *, raw=None, gzip_body=True, encoding=None):
    """What the plugin's client does: GET without a body, else POST gzip-compressed JSON
    (``encoding``: a Content-Encoding to send with a body given as is)."""
    headers, body, method = {}, None, "GET"
    if data is not None or raw is not None:
        method = "POST"
        body = raw if raw is not None else json.dumps(data).encode()
        headers["Content-Type"] = "application/json"
        if gzip_body:
            body = gzip.compress(body)
            headers["Content-Encoding"] = "gzip"
        elif encoding is not None:
            headers["Content-Encoding"] = encoding
    request = urllib.request.Request(root + path, data=body, headers=headers, method=method)
    try:
        with urllib.request.urlopen(request, timeout=120) as response:
            return response.status, response.headers.get_content_type(), json.load(response)
    except urllib.error.HTTPError as error:
        return error.status, error.headers.get_content_type(), json.loads(error.read().decode())


def show_points(n, rng):
    source = grid_formation(n, columns=int(math.sqrt(n)), spacing_m=3.0).offsets
    target = sphere_formation(n, radius_m=max(10.0, 1.5 * math.sqrt(n))).offsets + [0, 0, 40.0]
    return source[rng.permutation(n)], target


def test_version_and_limits_as_the_client_reads_them(server):
    status, kind, version = call(server, "queries/version")
    assert status == 200 and kind == "application/json"
    assert tuple(int(p) for p in version["version"].split(".")) >= (2, 31, 3)  # the plugin's minimum backend
    status, _, limits = call(server, "queries/limits")
    assert status == 200 and limits["num_drones"] == MAX_POINTS >= 25_000  # what is refused above it
    assert {"match-points", "plan-transition"} <= set(limits["features"])


@pytest.mark.parametrize("n_source,n_target", [(40, 40), (45, 40), (40, 45)])
def test_match_points_equals_the_library_and_handles_spares_and_empty_targets(server, n_source, n_target):
    rng = np.random.default_rng(n_source * 100 + n_target)
    source, target = rng.uniform(0, 200, (n_source, 3)), rng.uniform(0, 200, (n_target, 3))
    status, _, answer = call(server, "operations/match-points", {"version": 1, "source": source.tolist(),
                                                                 "target": target.tolist(), "radius": 0.25})
    expected = match_points(source, target, radius=0.25)
    assert status == 200 and answer["version"] == 1
    assert answer["mapping"] == expected.mapping and answer["clearance"] == pytest.approx(expected.clearance_m)
    assert len(answer["mapping"]) == n_target and answer["certified"]
    used = [m for m in answer["mapping"] if m is not None]
    assert len(used) == min(n_source, n_target) and len(set(used)) == len(used)
    assert answer["mapping"].count(None) == max(0, n_target - n_source)


def test_clearance_is_the_true_closest_approach_of_the_synchronized_lines():
    rng = np.random.default_rng(3)
    start, goal = rng.uniform(0, 30, (25, 3)), rng.uniform(0, 30, (25, 3))
    beta = np.linspace(0, 1, 4001)[:, None, None]
    path = start[None] + beta * (goal - start)[None]
    sampled = min(np.linalg.norm(path[:, i] - path[:, j], axis=1).min() for i in range(25) for j in range(i + 1, 25))
    exact = transition_clearance(start, goal)
    assert exact <= sampled + 1e-12 and sampled - exact < 1e-3


def test_plan_transition_respects_the_limits_and_keeps_the_proof(server):
    rng = np.random.default_rng(4)
    source, target = show_points(300, rng)
    request = {"version": 1, "source": source.tolist(), "target": target.tolist(), "max_velocity_xy": 6.0,
               "max_velocity_z": 2.0, "max_velocity_z_up": 3.0, "max_acceleration": 3.5,
               "transition_method": "const_jerk", "matching_method": "optimal"}
    status, _, answer = call(server, "operations/plan-transition", request)
    expected = plan_transition(source, target, max_velocity_xy=6.0, max_velocity_z=2.0, max_velocity_z_up=3.0,
                               max_acceleration=3.5)
    assert status == 200 and answer["version"] == 1 and answer["mapping"] == expected.mapping  # the client's check
    assert answer["durations"] == expected.durations_s and set(answer["start_times"]) == {0.0}
    duration = answer["durations"][0]
    assert len(set(answer["durations"])) == 1 and duration > 0  # synchronized: one shared profile
    moved = target - source[answer["mapping"]]
    assert (1.5 * np.hypot(moved[:, 0], moved[:, 1]) / duration <= 6.0 + 1e-9).all()
    assert (1.5 * np.clip(moved[:, 2], 0, None) / duration <= 3.0 + 1e-9).all()
    assert (1.5 * np.clip(-moved[:, 2], 0, None) / duration <= 2.0 + 1e-9).all()
    assert (6.0 * np.linalg.norm(moved, axis=1) / duration**2 <= 3.5 + 1e-9).all()
    # grid 3 m apart, sphere slots farther apart: CAPT's 2√2 R condition holds for R = 1.06 m
    assert answer["clearance"] >= 3.0 / math.sqrt(2) - 1e-9 and answer["certified"]


BAD = [
    ("operations/match-points", {"version": 1, "source": [[0, 0, 0]]}, "target: Field required"),
    ("operations/match-points", {"version": 1, "source": [[0, 0]], "target": [[0, 0, 0]]}, "source.0"),
    ("operations/match-points", {"version": 2, "source": [[0, 0, 0]], "target": [[0, 0, 0]]}, "version"),
    ("operations/match-points", {"version": 1, "source": [[0, 0, float("nan")]], "target": [[0, 0, 0]]},
     "source.0.2: Input should be a finite number"),
    ("operations/match-points", {"version": 1, "source": [], "target": [[0, 0, 0]]}, "source: List should have at least 1 item"),
    ("operations/match-points", {"version": 1, "source": [[0, 0, 0]], "target": [[1, 0, 0]], "radius": -1},
     "radius"),
    ("operations/plan-transition", {"version": 1, "source": [[0, 0, 0]], "target": [[1, 0, 0]],
                                    "max_velocity_xy": 5, "max_velocity_z": 2, "max_acceleration": 0}, "max_acceleration"),
    ("operations/plan-transition", {"version": 1, "source": [[0, 0, 0]], "target": [[1, 0, 0]], "max_velocity_xy": 5,
                                    "max_velocity_z": 2, "max_acceleration": 1, "matching_method": "greedy"},
     "matching_method: 'greedy' is not provided"),
    ("operations/match-points", [1, 2, 3], "expected a JSON object"),
    ("operations/render", {"input": {}}, "input.format: None is not served"),
    ("operations/plan-smart-rth", {"version": 1}, "source: Field required"),
    ("operations/no-such-thing", {"version": 1}, "not provided by swarmshape"),
]


@pytest.mark.parametrize("path,data,detail", BAD, ids=[f"{p}-{d}" for p, _, d in BAD])
def test_bad_requests_get_400_with_a_one_line_detail(server, path, data, detail):
    status, kind, answer = call(server, path, data)
    assert status == 400 and kind == "application/json"
    assert detail in answer["detail"] and "\n" not in answer["detail"] and "Traceback" not in answer["detail"]


def test_malformed_bodies_and_limits(server):
    assert call(server, "operations/match-points", raw=b"\x1f\x8bnot gzip", gzip_body=False)[0] == 400
    status, _, answer = call(server, "operations/match-points", raw=b"{not json")
    assert status == 400 and "not valid JSON" in answer["detail"]
    too_many = {"version": 1, "source": [[0, 0, 0]] * (MAX_POINTS + 1), "target": [[0, 0, 0]]}
    status, _, answer = call(server, "operations/match-points", too_many)
    assert status == 400 and "source" in answer["detail"]
    assert call(server, "queries/version")[0] == 200  # still up and answering


@pytest.mark.parametrize("operation", ["operations/match-points", "operations/plan-transition",
                                       "operations/plan-smart-rth"])
def test_deep_truncated_and_padded_bodies_are_400(server, operation):
    """Issue 33: JSON nested thousands deep was a 500 (RecursionError); a gzip stream cut short or
    followed by more bytes was read as if whole (the render operation refused them already)."""
    deep = b"[" * 100_000 + b"]" * 100_000
    status, _, answer = call(server, operation, raw=deep)
    assert status == 400 and answer["detail"] == "request body: JSON nested too deep"
    whole = gzip.compress(json.dumps({"version": 1, "source": [[0, 0, 0]], "target": [[1, 0, 0]]}).encode())
    status, _, answer = call(server, operation, raw=whole[:-6], gzip_body=False, encoding="gzip")
    assert status == 400 and "the stream ends before its end" in answer["detail"]
    status, _, answer = call(server, operation, raw=whole + b"padding", gzip_body=False, encoding="gzip")
    assert status == 400 and "7 bytes after the stream" in answer["detail"]
    assert call(server, "queries/version")[0] == 200


def test_concurrent_requests_do_not_interfere(server):
    rng = np.random.default_rng(5)
    problems = [(rng.uniform(0, 100, (60, 3)), rng.uniform(0, 100, (60, 3))) for _ in range(8)]
    expected = [match_points(s, t).mapping for s, t in problems]
    request = lambda p: call(server, "operations/match-points",  # noqa: E731
                             {"version": 1, "source": p[0].tolist(), "target": p[1].tolist()})
    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(request, problems))
    assert [a[2]["mapping"] for a in answers] == expected


def test_plan_transition_cli(tmp_path, capsys):
    rng = np.random.default_rng(6)
    source, target = show_points(50, rng)
    np.savetxt(tmp_path / "a.csv", source, delimiter=",", header="x,y,z", comments="")
    np.savetxt(tmp_path / "b.csv", target, delimiter=",")
    assert main(["plan-transition", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"), "--max-accel", "2.0",
                 "--out", str(tmp_path / "plan.json")]) == 0
    plan = json.loads((tmp_path / "plan.json").read_text())
    library = plan_transition(source, target, max_velocity_xy=8.0, max_velocity_z=3.0, max_acceleration=2.0)
    assert plan["mapping"] == library.mapping and plan["durations"] == library.durations_s
    (tmp_path / "bad.csv").write_text("1,2\n")
    assert main(["plan-transition", str(tmp_path / "bad.csv"), str(tmp_path / "b.csv")]) == 2
    assert "source: expected rows of 3 finite numbers" in capsys.readouterr().err
    assert main(["plan-transition", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"), "--max-accel", "-1"]) == 2
