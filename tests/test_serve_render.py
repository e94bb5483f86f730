"""`operations/render`, `multi-render` and `create-static-formation` of `swarmshape serve`, requested as the plugin does.

Requests are built as ``sbstudio/api/studio.py`` ``export()`` builds them (skybrush-io/studio-blender):
``{"input": {"format": "json", "data": show}, "output": {...}}`` with trajectories as
``Trajectory.as_dict`` writes them (version 2: base64 little-endian float32 ``t, x, y, z``; 1:
keypoints; 0: sample lists), lights as ``LightProgram.as_dict`` and validation as
``SafetyCheckParams.as_dict``; posted gzip-compressed (``call`` from test_serve). The rendered
``.skyc`` is read back with ``read_skyc`` and compared with the samples sent.
"""

import base64
import gzip
import io
import json
import urllib.request
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmshape.shows import read_skybrush, read_skyc

from test_serve import call, server  # noqa: F401  (the fixture, one server for this module)

VALIDATION = {"maxAltitude": 150.0, "maxVelocityXY": 8.0, "maxVelocityZ": 3.0, "minDistance": 3.0,
              "minNavAltitude": 2.5}


def samples(n_drones=6, seconds=20.0, fps=4, spacing=5.0):
    """Drones on a line at 3 m, rising while they turn on circles: (t (T,), positions (N, T, 3)); smooth,
    gentle (well within every limit), ``spacing`` apart."""
    t = np.arange(0, seconds * fps + 1) / fps
    ease = 0.5 * (1 - np.cos(np.pi * t / seconds))
    lift = 3.0 + 12.0 * ease
    out = []
    for i in range(n_drones):
        angle = 1.5 * ease
        base = np.array([spacing * i, 0.0, 0.0])
        ring = np.column_stack([np.cos(angle) - 1, np.sin(angle), np.zeros_like(t)]) * 4.0
        out.append(base + ring + np.column_stack([0 * t, 0 * t, lift]))
    return t, np.array(out)


def trajectory(t, p, version):
    rows = np.column_stack([t, p])
    if version == 2:
        return {"points": base64.b64encode(rows.astype("<f4").tobytes()).decode("ascii"), "version": 2}
    if version == 0:
        return {"points": [[round(v, 3) for v in row] for row in rows.tolist()], "version": 0}
    return {"points": [[round(r[0], 3), [round(v, 3) for v in r[1:]], []] for r in rows.tolist()], "version": 1}


def export_request(t, positions, *, version=2, output=None, outputs=None, lights=True, validation=VALIDATION):
    names = [f"Drone {i + 1}" for i in range(len(positions))]
    drones = []
    for i, name in enumerate(names):
        program = {"data": [[0.0, [255, 0, 0], 0], [5.0, [0, 0, 255], 1], [10.0, [0, 255, 0], 0]], "version": 1} \
            if lights else {"data": [], "version": 1}
        drones.append({"type": "generic", "settings": {"name": name, "lights": program,
                                                       "trajectory": trajectory(t, positions[i], version)}})
    data = {"input": {"format": "json", "data": {
        "version": 1, "environment": {"type": "outdoor"},
        "settings": {"cues": {"items": [], "version": 1}, "validation": validation},
        "swarm": {"drones": drones}, "meta": {"title": "test show"}, "media": {}}}}
    if outputs is not None:
        data["outputs"] = outputs
    else:
        data["output"] = output or {"format": "skyc"}
    return data


def post_bytes(root, path, data):
    body = gzip.compress(json.dumps(data).encode())
    request = urllib.request.Request(root + path, data=body, method="POST",
                                     headers={"Content-Type": "application/json", "Content-Encoding": "gzip"})
    with urllib.request.urlopen(request, timeout=120) as response:
        return response.status, response.headers, response.read()


@pytest.mark.parametrize("version,mode", [(2, "production"), (2, "draft"), (0, "production"), (1, "production")])
def test_render_skyc_round_trips_within_the_deviation(server, tmp_path, version, mode):  # noqa: F811
    t, positions = samples()
    output = {"format": "skyc"} if mode == "production" else {"format": "skyc", "mode": "draft"}
    status, headers, body = post_bytes(server, "operations/render", export_request(t, positions, version=version,
                                                                                   output=output))
    assert status == 200 and headers.get_content_type() == "application/octet-stream"
    assert headers["X-Swarmshape-Show-Check"].startswith("PASS")
    (tmp_path / "show.skyc").write_bytes(body)
    show = read_skyc(tmp_path / "show.skyc")
    assert show.names == tuple(f"Drone {i + 1}" for i in range(6)) and show.validation == VALIDATION
    flown = show.positions_at(t)
    limit = 0.05 + 0.002 if (version != 1 and mode == "production") else 0.001 + 1e-6  # fitted, or kept (mm, f32)
    assert np.abs(flown - positions).max() <= limit
    if version == 2 and mode == "draft":
        assert show.n_keypoints == positions.shape[0] * positions.shape[1] and not show.curved
    if version == 2 and mode == "production":
        assert show.curved and show.n_keypoints < positions.shape[0] * positions.shape[1]
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        spec = json.loads(archive.read("show.json"))
        report = json.loads(archive.read("swarmshape/show-check.json"))
    assert spec["environment"] == {"type": "outdoor"} and spec["settings"]["validation"] == VALIDATION
    assert report["passed"] and report["n_drones"] == 6
    lights = spec["swarm"]["drones"][0]["settings"]["lights"]
    # red set at 0, faded to blue over 0-5 s (the blue point fades), green set at 10 s
    program = base64.b64decode(lights["data"])
    assert program[:5] == bytes([0x04, 255, 0, 0, 0]) and program[5:9] == bytes([0x08, 0, 0, 255])


@pytest.mark.parametrize("version", [2, 0, 1])
def test_a_streamed_render_is_the_render_of_the_whole_document(version):
    """The server reads a render body as a stream, each drone as it arrives: the answer is the
    one the whole document gives (every drone kept, in order, with its lights)."""
    from swarmshape.serve.work import handle, render

    t, positions = samples(n_drones=5)
    request = export_request(t, positions, version=version, outputs=[{"format": "skyc"}, {"format": "csv"}])
    request["input"]["data"]["swarm"]["drones"][3]["settings"]["lights"]["data"][1][1] = [1, 2, 3]
    streamed = handle("multi-render", gzip.compress(json.dumps(request, indent=1).encode()), "gzip")
    whole = render(json.loads(json.dumps(request)), multi=True)
    assert streamed.status == 200 and streamed.headers == whole.headers
    assert zip_members(streamed.body) == zip_members(whole.body)  # the members' times are the clock's


def zip_members(body: bytes) -> dict:
    """Every member of a ZIP by name, a ZIP inside it read the same way (not its bytes: they hold times)."""
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    return {name: zip_members(data) if data[:4] == b"PK\x03\x04" else data for name, data in members.items()}


def test_a_production_fit_in_blocks_joins_every_drone_within_the_deviation(monkeypatch, tmp_path):
    """Production renders fit a block of drones at a time; joined, every drone keeps its name, its
    curves (control points of its own segments) and its lights, within 5 cm of its samples."""
    import swarmshape.shows.render_input as render_input
    from swarmshape.shows import parse_render_show

    t, positions = samples(n_drones=7)
    data = export_request(t, positions)["input"]["data"]
    whole = parse_render_show(data)
    monkeypatch.setattr(render_input, "FIT_BLOCK", 3)
    blocked = parse_render_show(data)
    assert blocked.show.names == whole.show.names and blocked.show.curved
    assert blocked.show.lights == whole.show.lights and blocked.show.validation == VALIDATION
    assert np.abs(blocked.show.positions_at(t) - positions).max() <= 0.05 + 1e-6
    for drone in (0, 3, 6):  # the first of each block
        np.testing.assert_array_equal(blocked.show.keypoints(drone)[2], whole.show.keypoints(drone)[2])


def test_a_render_body_is_spooled_and_removed_once_answered(server, tmp_path):  # noqa: F811
    import tempfile
    from pathlib import Path

    def spooled():
        return sorted(Path(tempfile.gettempdir()).glob("swarmshape-render-*"))

    before = spooled()
    t, positions = samples(n_drones=2)
    assert post_bytes(server, "operations/render", export_request(t, positions))[0] == 200
    status, _, answer = call(server, "operations/render", bad_show(_time_back))
    assert status == 400 and "time goes back" in answer["detail"]
    assert spooled() == before


def test_a_render_body_past_its_decompressed_limit_is_refused():
    from swarmshape.serve.work import BadRequest, render_data

    t, positions = samples(n_drones=2)
    body = gzip.compress(json.dumps(export_request(t, positions)).encode())
    assert render_data(body, "gzip", limit=10**6)["input"]["data"]["swarm"]["drones"][1].name == "Drone 2"
    with pytest.raises(BadRequest, match="request body: more than 2000 bytes once decompressed"):
        render_data(body, "gzip", limit=2000)
    with pytest.raises(BadRequest, match="request body: not valid gzip"):
        render_data(body[:-30], "gzip")
    with pytest.raises(BadRequest, match=r"request body: not valid JSON \(expecting"):
        render_data(gzip.compress(b'{"input": {"data" {'), "gzip")


def test_light_bytecode_fades_into_a_point_marked_fade():
    from swarmshape.shows import encode_lights, lights_at

    steps = (np.array([0.0, 5.0, 10.0]), np.array([[255, 0, 0], [0, 0, 255], [0, 255, 0]], np.uint8),
             np.array([False, True, False]))
    program = base64.b64decode(encode_lights(steps, 20.0))
    # set red (hold 0), fade to blue over 5 s = 250 ticks (LEB128 0xFA 0x01), hold blue 5 s, green 10 s, end
    assert program == bytes([0x04, 255, 0, 0, 0, 0x08, 0, 0, 255, 0xFA, 0x01, 0x04, 0, 0, 255, 0xFA, 0x01,
                             0x04, 0, 255, 0, 0xF4, 0x03, 0x00])
    assert lights_at(steps, [2.5, 7.0, 12.0]).tolist() == [[128, 0, 128], [0, 0, 255], [0, 255, 0]]


def test_render_csv_is_the_importers_layout_at_fps(server, tmp_path):  # noqa: F811
    t, positions = samples(n_drones=3)
    status, headers, body = post_bytes(server, "operations/render", export_request(
        t, positions, output={"format": "csv", "parameters": {"fps": 2}}))
    assert status == 200 and headers.get_content_type() == "application/zip"
    (tmp_path / "show.zip").write_bytes(body)
    table = read_skybrush(tmp_path / "show.zip")
    assert list(table) == ["Drone 1", "Drone 2", "Drone 3"]
    times, points, colours = table["Drone 2"]
    assert np.allclose(times, t[::2]) and np.abs(points - positions[1][::2]).max() <= 0.05 + 0.002
    assert colours[0].tolist() == [255, 0, 0] and colours[-1].tolist() == [0, 255, 0]
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        assert archive.read("Drone 1.csv").decode().splitlines()[0] == "Time_msec,X,Y,Z,R,G,B"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10**12), st.integers(-10**10, 10**10), st.integers(-10**10, 10**10),
                          st.integers(-2500, 2500), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255)),
                min_size=1, max_size=40))
def test_csv_rows_are_the_python_formatting_of_each_row(rows):
    """The compiled CSV writer gives what ``f"{ms},{x / 1000:.3f},…"`` gives, row for row (signs,
    zeros, fractions under a metre, long times)."""
    from swarmshape.shows.render import csv_rows

    expected = "".join(f"{r[0]},{r[1] / 1000:.3f},{r[2] / 1000:.3f},{r[3] / 1000:.3f},{r[4]},{r[5]},{r[6]}\n"
                       for r in rows)
    assert csv_rows(np.array(rows, np.int64)) == expected.encode()


def test_multi_render_answers_one_zip_of_every_output(server, tmp_path):  # noqa: F811
    t, positions = samples(n_drones=2)
    outputs = [{"format": "skyc", "mode": "draft", "parameters": {}}, {"format": "csv", "mode": "draft",
                                                                       "parameters": {"fps": 4}}]
    status, headers, body = post_bytes(server, "operations/multi-render", export_request(t, positions,
                                                                                         outputs=outputs))
    assert status == 200 and headers.get_content_type() == "application/zip"
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        assert sorted(archive.namelist()) == ["show.skyc", "show.zip"]
        (tmp_path / "a.skyc").write_bytes(archive.read("show.skyc"))
    assert read_skyc(tmp_path / "a.skyc").n_drones == 2


def test_a_show_that_breaks_its_limits_renders_with_the_problems_listed(server, tmp_path):  # noqa: F811
    t, positions = samples(n_drones=4, spacing=2.0)  # 2 m apart under a 3 m minimum distance, once airborne
    status, headers, body = post_bytes(server, "operations/render", export_request(t, positions))
    verdict = headers["X-Swarmshape-Show-Check"]
    assert status == 200 and verdict.startswith("FAIL: proximity (3)") and "Drone 1 & Drone 2" in verdict
    with zipfile.ZipFile(io.BytesIO(body)) as archive:
        report = json.loads(archive.read("swarmshape/show-check.json"))
    assert not report["passed"] and report["violations"][0]["kind"] == "proximity"
    assert report["violations"][0]["worst"][0]["value"] == pytest.approx(2.0, abs=1e-3)


def bad_show(mutate):
    t, positions = samples(n_drones=2)
    data = export_request(t, positions, version=0)
    mutate(data["input"]["data"]["swarm"]["drones"], data)
    return data


def _time_back(drones, _):
    drones[1]["settings"]["trajectory"]["points"][5][0] = 0.5


def _nan(drones, _):
    drones[0]["settings"]["trajectory"]["points"][3][2] = float("nan")


def _short(drones, request):
    for drone in drones:  # the plugin's default: version 2; one sample of Drone 1 is missing its z
        t, p = np.array([row[0] for row in drone["settings"]["trajectory"]["points"]]), \
            np.array([row[1:] for row in drone["settings"]["trajectory"]["points"]])
        drone["settings"]["trajectory"] = trajectory(t, p, 2)
    raw = base64.b64decode(drones[0]["settings"]["trajectory"]["points"])[:-4]
    drones[0]["settings"]["trajectory"]["points"] = base64.b64encode(raw).decode()


def _mixed(drones, _):
    drones[1]["settings"]["trajectory"] = trajectory(np.arange(3.0), np.zeros((3, 3)), 2)


BAD_RENDERS = [
    ("unknown input format", lambda d, r: r["input"].update(format="dss"), "input.format: 'dss' is not served"),
    ("unknown output", lambda d, r: r.update(output={"format": "vviz"}), "output.format: 'vviz' is not served"),
    ("no drones", lambda d, r: d.clear(), "the show contains no drones"),
    ("time going back", _time_back, "drone 'Drone 2': keypoint 6: time goes back"),
    ("NaN", _nan, "drone 'Drone 1': keypoint 4: position is not three finite numbers"),
    ("unequal lengths", _short, "drone 'Drone 1': trajectory version 2: 323 floats, not whole t, x, y, z samples"),
    ("mixed versions", _mixed, "have trajectory versions 0 and 2"),
    ("string number", lambda d, r: d[0]["settings"]["trajectory"]["points"][0].__setitem__(1, "1"),
     "points must be [t, x, y, z] numbers"),
    ("boolean version", lambda d, r: d[0]["settings"]["trajectory"].update(version=True),
     "drone 'Drone 1': trajectory must be an object of version 0, 1 or 2, got True"),
]


@pytest.mark.parametrize("name,mutate,detail", BAD_RENDERS, ids=[b[0] for b in BAD_RENDERS])
def test_bad_render_input_is_a_400_with_one_line(server, name, mutate, detail):  # noqa: F811
    status, kind, answer = call(server, "operations/render", bad_show(mutate))
    assert status == 400 and kind == "application/json", answer
    assert detail in answer["detail"] and "\n" not in answer["detail"]


SVG = ('<svg xmlns="http://www.w3.org/2000/svg" width="100" height="50">'
       '<rect x="0" y="0" width="100" height="50" stroke="#ff0000" fill="none"/>'
       '<circle cx="50" cy="25" r="10" style="fill:blue"/></svg>')


def test_create_static_formation_samples_the_svg_evenly(server):  # noqa: F811
    request = {"version": 1, "method": "svg", "parameters": {"version": 1, "source": SVG, "n": 60, "size": 20.0,
                                                             "angle": 30.0}}
    status, _, answer = call(server, "operations/create-static-formation", request)
    assert status == 200 and answer["version"] == 1
    points, colours = np.array(answer["points"]), np.array(answer["colors"])
    assert points.shape == (60, 3) and colours.shape == (60, 3) and (points[:, 2] == 0).all()
    # larger extent 20 m: the rectangle's width, across; its height 10 m, up
    assert np.ptp(points[:, 1]) == pytest.approx(20.0) and np.ptp(points[:, 0]) == pytest.approx(10.0)
    red = (colours == [255, 0, 0]).all(axis=1)
    blue = (colours == [0, 0, 255]).all(axis=1)
    assert red.sum() + blue.sum() == 60
    # the rectangle's 4 corners are points; points share the perimeters (60 m and 2π·2 m) by length
    corners = np.array([[5, -10], [5, 10], [-5, 10], [-5, -10]])
    assert all(np.linalg.norm(points[red][:, :2] - c, axis=1).min() < 1e-9 for c in corners)
    assert abs(red.sum() - 60 * 60 / (60 + 4 * np.pi)) <= 1.5
    gaps = np.linalg.norm(points[blue][:, None, :2] - points[blue][None, :, :2], axis=2)
    np.fill_diagonal(gaps, np.inf)
    nearest = gaps.min(axis=1)
    assert nearest.max() / nearest.min() < 1.05  # evenly spaced along the circle


@pytest.mark.parametrize("source,detail", [("<svg xmlns='http://www.w3.org/2000/svg'></svg>", "no path"),
                                           ("not svg", "not an SVG document")])
def test_create_static_formation_refuses_what_it_cannot_sample(server, source, detail):  # noqa: F811
    request = {"version": 1, "method": "svg", "parameters": {"version": 1, "source": source, "n": 10, "size": 20.0,
                                                             "angle": 30.0}}
    status, _, answer = call(server, "operations/create-static-formation", request)
    assert status == 400 and detail in answer["detail"]


def test_transforms_and_group_colours_are_applied():
    """A group's translate and an element's scale move the points (they were ignored: both squares
    then sat on top of each other), and a path without a colour takes its group's."""
    from swarmshape.shows.svg_points import svg_points

    source = ('<svg xmlns="http://www.w3.org/2000/svg"><g transform="translate(100,0)" stroke="#00ff00">'
              '<rect x="0" y="0" width="10" height="10" fill="none"/></g>'
              '<rect x="0" y="0" width="5" height="5" transform="scale(2)" stroke="#0000ff" fill="none"/></svg>')
    result = svg_points(source, 8, size=110.0, angle_deg=30.0)  # 8 corners: every point on one
    across, up = result.points[:, 1], result.points[:, 0]  # drawing x, and -y, centred; scale 1 (extent 110)
    green = (result.colors == [0, 255, 0]).all(axis=1)
    blue = (result.colors == [0, 0, 255]).all(axis=1)
    assert green.sum() == 4 and blue.sum() == 4
    np.testing.assert_allclose(sorted(set(np.round(across[green], 9))), [45.0, 55.0])  # x 100..110, centred at 55
    np.testing.assert_allclose(sorted(set(np.round(across[blue], 9))), [-55.0, -45.0])  # x 0..10 (scaled 2x)
    np.testing.assert_allclose(sorted(set(np.round(up, 9))), [-5.0, 5.0])


def test_an_unreadable_transform_is_one_line():
    from swarmshape.shows.svg_points import svg_points

    source = '<svg xmlns="http://www.w3.org/2000/svg"><rect width="5" height="5" transform="spin(3)"/></svg>'
    with pytest.raises(ValueError, match=r"^source: not an SVG document svgpathtools can read") as error:
        svg_points(source, 4)
    assert "\n" not in str(error.value)


def plot_request(t, positions, plots="stats,pos,vel,drift,nn"):
    """As ``generate_plots()`` in sbstudio/api/studio.py builds it: no lights, no environment."""
    drones = [{"type": "generic", "settings": {"name": f"Drone {i + 1}", "trajectory": trajectory(t, p, 2)}}
              for i, p in enumerate(positions)]
    return {"input": {"format": "json", "data": {
        "version": 1, "settings": {"cues": {"items": [{"time": 5.0, "name": "cue"}], "version": 1},
                                   "validation": VALIDATION},
        "swarm": {"drones": drones}, "meta": {}}},
        "output": {"format": "plot", "parameters": {"plots": plots, "fps": 4, "single_file": True}}}


def test_plot_answers_a_pdf_with_a_page_per_plot(server):  # noqa: F811
    t, positions = samples()
    status, headers, body = post_bytes(server, "operations/render", plot_request(t, positions))
    assert status == 200 and headers.get_content_type() == "application/pdf" and body.startswith(b"%PDF")
    assert body.count(b"/Type /Page\n") + body.count(b"/Type /Page ") + body.count(b"/Type /Page>") == 5
    status, _, body = post_bytes(server, "operations/render", plot_request(t, positions, "stats,indiv"))
    assert status == 200 and body.count(b"/Type /Page\n") + body.count(b"/Type /Page ") \
        + body.count(b"/Type /Page>") == 1 + 6  # the report, then one page per drone


def test_a_plot_name_the_server_does_not_know_is_a_400(server):  # noqa: F811
    t, positions = samples()
    status, _, answer = call(server, "operations/render", plot_request(t, positions, "stats,heatmap"))
    assert status == 400 and "parameters.plots: 'heatmap' is not a plot" in answer["detail"]


def test_the_plotted_series_are_the_samples_own_figures():
    """What the pages draw, against brute force on the same samples: the closest pair, the fastest
    horizontal speed and the altitude band."""
    from swarmshape.shows import parse_render_show
    from swarmshape.viz.show_plots import sample_times, swarm_series

    t, positions = samples(n_drones=7, spacing=3.5)
    shown = parse_render_show(plot_request(t, positions)["input"]["data"], mode="draft")
    times = sample_times(shown.show, 4)
    series = swarm_series(shown.show, times, keep=3)
    flown = shown.show.positions_at(times)  # (N, T, 3)
    gaps = np.linalg.norm(flown[:, None] - flown[None, :], axis=-1)
    gaps[np.arange(7), np.arange(7)] = np.inf
    np.testing.assert_allclose(series["closest"], gaps.min(axis=(0, 1)), rtol=1e-12)
    speed = np.hypot(*np.moveaxis(np.diff(flown[..., :2], axis=1), -1, 0)) / np.diff(times)
    np.testing.assert_allclose(series["speed_max"][1:], speed.max(axis=0), rtol=1e-12)
    np.testing.assert_allclose(series["low"][:, 2], flown[..., 2].min(axis=0))
    np.testing.assert_allclose(series["high"][:, 2], flown[..., 2].max(axis=0))
    assert series["kept_position"].shape == (3, times.size, 3)
