"""The 3-D viewer: its data encoding, and the page itself driven in a real Chromium."""

import os
import shutil

import numpy as np
import pytest

from swarmshape.cli import main
from swarmshape.sim.recorder import open_recording
from swarmshape.viz.viewer import MISSING, decode_track, encode_track

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
BROWSER_ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
#: the page's tests must run: a missing browser fails instead of skipping (.ci/run sets it; so does CI=true)
BROWSER_REQUIRED = os.environ.get("SWARMSHAPE_REQUIRE_BROWSER") == "1" or os.environ.get("CI", "").lower() in ("1", "true")


def half_steps(positions, slots):
    """(3,) m: the encoding's stated error per axis, half its quantisation step ``(high - low) / 65534``
    over the bounding box of every finite position and slot, computed here from the run's arrays."""
    points = np.concatenate([np.asarray(positions, float).reshape(-1, 3), np.asarray(slots, float).reshape(-1, 3)])
    points = points[np.isfinite(points).all(axis=1)]
    return np.maximum(points.max(axis=0) - points.min(axis=0), 1e-6) / 65534 / 2


@pytest.mark.parametrize("seed", range(3))
def test_track_encoding_round_trips_within_half_a_step(seed):
    rng = np.random.default_rng(seed)
    track = np.cumsum(rng.normal(0, 3, (40, 25, 3)), axis=0) + [100, -50, 3000]
    track[7, 3] = np.nan  # no value (e.g. no slot)
    low, high = np.nanmin(track.reshape(-1, 3), axis=0), np.nanmax(track.reshape(-1, 3), axis=0)
    step = (high - low) / 65534
    decoded = decode_track(encode_track(track, low, step, 40), track.shape, low, step)
    assert np.isnan(decoded[7, 3]).all() and np.isnan(decoded).sum() == 3
    finite = ~np.isnan(track)
    assert np.abs(decoded[finite] - track[finite]).max() <= step.max() / 2 + 1e-9
    ints = rng.integers(-1, 3000, (40, 25))
    np.testing.assert_array_equal(decode_track(encode_track(ints, None, None, 40), ints.shape), ints)
    assert MISSING == -32768


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """exp2 through its switch (in memory) and a small streamed run, each with its viewer."""
    root = tmp_path_factory.mktemp("viewer")
    exp2, streamed = root / "exp2", root / "streamed"
    assert main(["run", "exp2", "--out", str(exp2), "--quiet", "--no-figures", "--set", "duration_s=24.0"]) == 0
    assert main(["run", "exp1", "--out", str(streamed), "--quiet", "--no-figures", "--record", "stream",
                 "--set", "duration_s=3.0", "--set", "swarm.n_drones=30"]) == 0
    for folder in (exp2, streamed):
        assert main(["view", str(folder)]) == 0
    return exp2, streamed


def test_view_of_a_folder_without_a_run_is_a_one_line_error(tmp_path, capsys):
    assert main(["view", str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("swarmshape: view:") and "summary.json" in error and "\n" not in error


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        message = "no Chromium on this machine (.ci/run installs Debian's chromium package)"
        if BROWSER_REQUIRED:
            pytest.fail(f"{message}, and SWARMSHAPE_REQUIRE_BROWSER=1 or CI asks for the viewer's tests", pytrace=False)
        pytest.skip(message)
    try:
        from playwright import sync_api
    except ImportError:
        message = "playwright is a test dependency: pip install -e '.[test]'"
        if BROWSER_REQUIRED:
            pytest.fail(message, pytrace=False)
        pytest.skip(message)
    with sync_api.sync_playwright() as playwright:
        instance = playwright.chromium.launch(executable_path=CHROMIUM, args=BROWSER_ARGS)
        yield instance
        instance.close()


def open_page(browser, page_path):
    page = browser.new_page(viewport={"width": 1000, "height": 700})
    problems = []
    page.on("console", lambda message: problems.append(message.text) if message.type == "error" else None)
    page.on("pageerror", lambda error: problems.append(str(error)))
    page.goto(page_path.resolve().as_uri())
    page.wait_for_function("document.body.dataset.ready === 'true'", timeout=60_000)
    return page, problems


def test_page_loads_and_shows_the_runs_numbers(browser, runs):
    exp2, _ = runs
    data = np.load(exp2 / "trajectories.npz")
    page, problems = open_page(browser, exp2 / "viewer.html")
    viewer = page.evaluate("({n: swarmshapeViewer.droneCount, t: swarmshapeViewer.frameCount, "
                           "times: swarmshapeViewer.times, precision: swarmshapeViewer.precisionM})")
    assert viewer["n"] == 120 and viewer["t"] == data["time_s"].size
    np.testing.assert_allclose(viewer["times"], data["time_s"], atol=1e-6)
    half = half_steps(data["position_m"], data["slot_position_m"])
    assert viewer["precision"] == pytest.approx(half.max(), rel=1e-12)  # what the page says is the encoding's
    for k in (0, 150, viewer["t"] - 1):
        assert page.evaluate(f"swarmshapeViewer.seek({k})") == k
        shown = np.array(page.evaluate(f"swarmshapeViewer.positionsAt({k})")).reshape(-1, 3)
        error = np.abs(shown - data["position_m"][k])
        assert (error <= half * (1 + 1e-9)).all()  # within half a step on every axis
        assert error.max() > 0.1 * half.min()  # and quantised indeed (not a copy of the float64 positions)
    assert problems == []


def test_slider_keys_and_play_change_the_frame(browser, runs):
    page, problems = open_page(browser, runs[0] / "viewer.html")
    page.eval_on_selector("#slider", "el => { el.value = 120; el.dispatchEvent(new Event('input')); }")
    assert page.evaluate("swarmshapeViewer.currentFrame") == 120
    page.keyboard.press("ArrowRight")
    assert page.evaluate("swarmshapeViewer.currentFrame") == 121
    page.evaluate("swarmshapeViewer.seek(0); swarmshapeViewer.play(16)")
    page.wait_for_function("swarmshapeViewer.currentFrame > 10", timeout=20_000)
    assert "t = " in page.inner_text("#clock")
    assert problems == []


def test_screenshot_shows_followers_and_the_leader_in_their_colours(browser, runs, tmp_path):
    from PIL import Image

    page, _ = open_page(browser, runs[0] / "viewer.html")
    page.evaluate("swarmshapeViewer.seek(60)")
    page.locator("#scene canvas").screenshot(path=str(tmp_path / "shot.png"))
    pixels = np.asarray(Image.open(tmp_path / "shot.png").convert("RGB")).astype(int).reshape(-1, 3)
    follower = np.abs(pixels - [31, 94, 181]).max(axis=1) <= 30
    leader = np.abs(pixels - [232, 115, 13]).max(axis=1) <= 40
    assert follower.sum() > 200  # 119 followers drawn as points of several pixels
    assert leader.sum() > 3
    assert (np.abs(pixels - [244, 244, 242]).max(axis=1) <= 3).mean() > 0.5  # and the background around them


def test_streamed_run_plays_its_hdf5_positions(browser, runs):
    streamed = runs[1]
    recording = open_recording(streamed / "trajectories.h5")
    stored = recording["position"]
    half = half_steps(stored[()], recording["slot_position"][()])
    page, problems = open_page(browser, streamed / "viewer.html")
    assert page.evaluate("swarmshapeViewer.precisionM") == pytest.approx(half.max(), rel=1e-12)
    last = stored.shape[0] - 1
    shown = np.array(page.evaluate(f"swarmshapeViewer.positionsAt({last})")).reshape(-1, 3)
    assert (np.abs(shown - stored[last]) <= half * (1 + 1e-9)).all()
    assert problems == []
