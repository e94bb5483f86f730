"""Viewer scale: 16,000 drones x 1,000 frames in headless Chromium — frames per second, file size.

Run:  python benchmarks/bench_viewer.py [--drones 16000] [--frames 1000] [--seconds 5]
      [--screenshot docs/viewer-show.png]

Writes a synthetic run (a sphere shell of N drones that morphs into a torus and back, recorded
every 0.1 s, through the same StreamRecorder a real run uses) and its viewer.html, opens it in
Debian's chromium through Playwright (software WebGL, swiftshader: no GPU on these machines),
plays it at a speed where every animation frame shows a new recorded frame, and counts the
animation frames the page draws in ``--seconds`` (target >= 30 per second). Prints the page
size, the time until the page is ready (decoding included), the frame rate, and how many
recorded frames were shown.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import numpy as np

from swarmshape.model.formations import sphere_formation, torus_formation
from swarmshape.sim.recorder import StreamRecorder
from swarmshape.viz.viewer import write_viewer


def synthetic_run(folder: Path, drones: int, frames: int) -> None:
    sphere = sphere_formation(drones, radius_m=120.0).offsets
    torus = torus_formation(drones, radius_m=110.0, tube_radius_m=45.0).offsets
    order = np.argsort(np.arctan2(torus[:, 1], torus[:, 0]))[np.argsort(np.argsort(np.arctan2(sphere[:, 1], sphere[:, 0])))]
    torus = torus[order]
    centre = np.array([0.0, 0.0, 130.0])
    recorder = StreamRecorder(folder / "trajectories.h5", frames, drones)
    previous = None
    for k in range(frames):
        blend = 0.5 - 0.5 * np.cos(2 * np.pi * k / frames)
        position = centre + (1 - blend) * sphere + blend * torus
        position[0] = centre
        velocity = np.zeros_like(position) if previous is None else (position - previous) / 0.1
        previous = position
        slot_of = np.arange(drones) - 1
        recorder.record(0.1 * k, position=position, velocity=velocity, accel=np.zeros_like(position),
                        thrust=np.zeros_like(position), slot_of=slot_of, slot_position=position, alive=np.ones(drones, bool),
                        leader_id=0, formation_index=0, rotor_speed_max=np.zeros(drones))
    recorder.finish({"scenario": "synthetic", "formation_names": ["morph"]})
    summary = {"scenario": f"synthetic {drones} x {frames}", "phases": [{"formation": "morph", "start_s": 0.0}],
               "faults": [], "transitions": [], "safety": {"closest_pairs": []}, "safety_distance_m": 2.0,
               "min_separation_m": None}
    (folder / "summary.json").write_text(json.dumps(summary))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=16000)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--folder", type=Path, default=Path("runs/bench-viewer"))
    parser.add_argument("--screenshot", type=Path, default=None)
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    args.folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    synthetic_run(args.folder, args.drones, args.frames)
    page_path = write_viewer(args.folder)
    written = time.perf_counter() - started
    chromium = shutil.which("chromium")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--use-gl=swiftshader",
                                                                             "--enable-unsafe-swiftshader"])
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        opened = time.perf_counter()
        page.goto(page_path.resolve().as_uri())
        page.wait_for_function("document.body.dataset.ready === 'true'", timeout=300_000)
        ready = time.perf_counter() - opened
        page.evaluate("swarmshapeViewer.seek(0); swarmshapeViewer.play(16)")
        before = page.evaluate("[swarmshapeViewer.animationFrames, performance.now()]")
        page.wait_for_timeout(args.seconds * 1000)
        after = page.evaluate("[swarmshapeViewer.animationFrames, performance.now(), swarmshapeViewer.currentFrame]")
        if args.screenshot:
            page.evaluate(f"swarmshapeViewer.seek({args.frames // 4})")
            page.screenshot(path=str(args.screenshot))
        browser.close()
    fps = (after[0] - before[0]) / ((after[1] - before[1]) / 1000)
    size = page_path.stat().st_size / 1e6
    raw = args.drones * args.frames * 3 * 2 * 2 / 1e6
    print(f"{args.drones} drones x {args.frames} frames: viewer.html {size:.1f} MB "
          f"(int16 positions + slots would be {raw:.0f} MB raw), written in {written:.1f} s")
    print(f"  page ready (decoded) in {ready:.1f} s; playing at 16x (1.6 recorded frames per 60 Hz frame):")
    print(f"  {fps:.1f} animation frames per second in headless Chromium with software WebGL "
          f"({'met' if fps >= 30 else 'NOT met'}: target >= 30); reached recorded frame {after[2]}")


if __name__ == "__main__":
    main()
