"""check-show at the largest show's size, and the .skyc render of a 16,000-drone show.

Run:  python benchmarks/bench_check_show.py [--drones 22580] [--minutes 10] [--render-drones 16000]
      [--plot-drones 2000 16000] [--skip-check] [--skip-render] [--skip-plot] [--folder runs/bench-check-show]

1. **check-show**: a synthetic show of ``--drones`` drones for ``--minutes`` minutes, keyframes at
   4 fps, straight between keyframes (as a zipped CSV show is flown): a carpet of drones 4 m apart
   that turns, breathes (spacing 3.6-4.4 m) and waves (±4 m), and above it 20 pairs of drones swinging
   head-on through each other (sinusoids, 7.9 m/s at the crossing): 10 pairs 2.7 m apart 0.1 s after
   a 5 Hz sample (mid-interval between two keyframes; 3.12 m apart at the samples), 5 pairs 2.7 m
   apart at a sample, 5 pairs 2.2 m apart. Times :func:`~swarmshape.shows.check_show` on it (the show
   in memory) and the whole process's peak memory; counts what a 5-samples-per-second check (Skybrush
   Viewer's) would have missed. Targets: <= 60 s, <= 4 GB.
2. **render**: a synthetic run folder (``trajectories.h5`` through the simulator's StreamRecorder,
   4 frames per second) of ``--render-drones`` drones for ``--minutes`` minutes (a sphere shell,
   radius 180 m, that morphs into a torus, ring 160 m and tube 70 m, and back every 5 minutes while
   turning), then ``swarmshape export RUN --format skyc`` timed (reading the run, fitting, writing;
   the second of two runs). Target <= 30 s. Then ``swarmshape check-show`` of the written file, end
   to end (its Bézier curves, reading included). The morph is a CAPT blend (squared-distance optimal
   matching, all drones on one schedule), so the drones stay more than 3 m apart.
3. **plot**: the validation plots (``render``'s ``plot`` output, the plugin's default pages
   ``stats,pos,vel,drift,nn`` at 4 samples per second) of the check-show carpet at each of
   ``--plot-drones`` drones for ``--minutes`` minutes: time (the continuous check excluded, it is
   part 1's) and the PDF's size.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from swarmshape.shows import check_show, sampled_misses, show_from_frames

FPS = 4


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def carpet_and_crossers(drones: int, minutes: float):
    """(times (T,), positions (T, N, 3) float32, names, expected near misses, of which between samples)."""
    times = np.round(np.arange(0, minutes * 60 * FPS + 1) / FPS, 3)
    crossers = 40
    carpet = drones - crossers
    columns = int(np.ceil(np.sqrt(carpet * 1.7)))
    rows = int(np.ceil(carpet / columns))
    gx, gy = np.meshgrid(np.arange(columns), np.arange(rows))
    base = np.stack([gx.ravel(), gy.ravel()], axis=1)[:carpet] * 4.0
    base -= base.mean(axis=0)
    positions = np.empty((times.size, drones, 3), np.float32)
    pair = np.arange(20)
    offset = np.where(pair < 15, 2.7, 2.2)
    phase = np.where((pair >= 10) & (pair < 15), 1.0, 1.1)  # crossing at a sample, or 0.1 s after one
    centre = np.stack([(pair % 5) * 150.0 - 300.0, (pair // 5) * 60.0 - 90.0], axis=1)
    omega = np.pi / 20  # one swing each way per 40 s: crossings every 20 s, at +0.1 s or +0.0 s after a sample
    for k, t in enumerate(times):
        angle = 0.01 * t
        scale = 1.0 + 0.1 * np.sin(2 * np.pi * t / 120.0)
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        xy = (base * scale) @ rotation.T
        positions[k, :carpet, :2] = xy
        positions[k, :carpet, 2] = 80.0 + 4.0 * np.sin(0.05 * base[:, 0] + 0.4 * t)
        swing = 50.0 * np.sin(omega * (t - phase))
        positions[k, carpet:carpet + 20, 0] = centre[:, 0] + swing
        positions[k, carpet:carpet + 20, 1] = centre[:, 1]
        positions[k, carpet + 20:, 0] = centre[:, 0] - swing
        positions[k, carpet + 20:, 1] = centre[:, 1] + offset
        positions[k, carpet:, 2] = 120.0
    names = [f"carpet_{i:05d}" for i in range(carpet)] + [f"crosser_{i:02d}a" for i in range(20)] + \
        [f"crosser_{i:02d}b" for i in range(20)]
    return times, positions, names


def bench_check(args) -> dict:
    started = time.perf_counter()
    times, frames, names = carpet_and_crossers(args.drones, args.minutes)
    show = show_from_frames(names, times, frames)
    del frames
    built = time.perf_counter() - started
    print(f"check-show: synthetic show of {show.n_drones:,} drones x {times.size:,} keyframes "
          f"({show.n_keypoints / 1e6:.1f} M keypoints, float32) built in {built:.1f} s; peak so far {peak_mb():,.0f} MB")
    tiny = show_from_frames(["a", "b"], times[:3], np.tile(np.float32([[0, 0, 50], [9, 0, 50]]), (3, 1, 1)))
    check_show(tiny)  # compiled (or loaded from numba's cache) for these dtypes before the clock starts
    started = time.perf_counter()
    result = check_show(show)
    elapsed = time.perf_counter() - started
    print(f"check_show: {elapsed:.1f} s (target <= 60 s), {result.windows:,} windows; "
          f"process peak memory {peak_mb():,.0f} MB (target <= 4,096 MB)")
    print("\n".join(f"  {line}" for line in result.lines(3)))
    started = time.perf_counter()
    missed = sampled_misses(show, result, 5.0)
    print("a 5 Hz check (Skybrush Viewer's rate) would have missed: "
          + (", ".join(f"{kind} {m} of {n}" for kind, (m, n) in missed.items()) or "nothing (no violations)")
          + f"  [{time.perf_counter() - started:.1f} s to count]")
    return {"seconds": elapsed, "peak_mb": peak_mb(), "windows": result.windows, "missed": missed,
            "violations": {v.kind: v.count for v in result.violations}}


def synthetic_run(folder: Path, drones: int, minutes: float) -> None:
    from swarmshape.model.formations import sphere_formation, torus_formation
    from swarmshape.sim.recorder import VECTORS, StreamRecorder

    from swarmshape import assign

    sphere = sphere_formation(drones, radius_m=180.0).offsets
    torus = torus_formation(drones, radius_m=160.0, tube_radius_m=70.0).offsets
    torus = torus[assign(sphere, torus, objective="sum_squared").slot_of]  # CAPT: the blend keeps them apart
    centre = np.array([0.0, 0.0, 200.0])
    frames = int(minutes * 60 * FPS) + 1
    recorder = StreamRecorder(folder / "trajectories.h5", frames, drones)

    def state(t):
        blend = 0.5 - 0.5 * np.cos(2 * np.pi * t / 300.0)
        rate = np.pi / 300.0 * np.sin(2 * np.pi * t / 300.0)  # d blend / dt
        angle, spin = 0.02 * t, 0.02
        shape = (1 - blend) * sphere + blend * torus
        rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
        position = centre + shape @ rotation.T
        velocity = (rate * (torus - sphere)) @ rotation.T + spin * np.stack(
            [-(position[:, 1] - centre[1]), position[:, 0] - centre[0], np.zeros(drones)], axis=1)
        return position, velocity

    for k in range(frames):
        t = k / FPS
        position, velocity = state(t)
        zeros = {key: np.zeros_like(position) for key in VECTORS if key not in ("position", "velocity", "slot_position")}
        recorder.record(t, position=position, velocity=velocity, slot_position=position, **zeros,
                        slot_of=np.arange(drones) - 1, alive=np.ones(drones, bool), leader_id=0, formation_index=0,
                        rotor_speed_max=np.zeros(drones))
    recorder.finish({"scenario": "synthetic", "formation_names": ["morph"]})
    summary = {"scenario": f"synthetic {drones} x {frames}", "phases": [], "faults": [], "transitions": [],
               "safety": {"closest_pairs": []}}
    (folder / "summary.json").write_text(json.dumps(summary))


def bench_render(args) -> dict:
    from swarmshape.cli import main

    folder = args.folder / f"run-{args.render_drones}"
    if not (folder / "summary.json").exists():
        folder.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        synthetic_run(folder, args.render_drones, args.minutes)
        print(f"render: wrote the synthetic run {folder} in {time.perf_counter() - started:.1f} s")
    out = args.folder / "show.skyc"
    for _ in range(2):  # the first run also compiles (or loads numba's cache); the second is timed
        started = time.perf_counter()
        assert main(["export", str(folder), "--format", "skyc", "--out", str(out)]) == 0
        elapsed = time.perf_counter() - started
    print(f"export --format skyc: {elapsed:.1f} s (target <= 30 s) for {args.render_drones:,} drones x "
          f"{args.minutes:g} min at {FPS} fps; {out.stat().st_size / 1e6:.1f} MB; process peak {peak_mb():,.0f} MB")
    # through GNU time: a child forked from this process would report this process's peak as its own
    timer = ["/usr/bin/time", "-f", "peak %M"] if Path("/usr/bin/time").exists() else []
    command = timer + [sys.executable, "-m", "swarmshape.cli", "check-show", str(out), "--max-altitude", "400",
                       "--list", "2"]
    for _ in range(2):  # the second run is timed (the first may compile the curve kernels)
        started = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        checked = time.perf_counter() - started
    lines, errors = done.stdout.splitlines(), done.stderr.splitlines()
    child = float(errors.pop().split()[1]) / 1024 if errors and errors[-1].startswith("peak") else float("nan")
    print(f"check-show of that .skyc (reading it included; ceiling raised to 400 m, the morph flies at 20-380 m): "
          f"{checked:.1f} s, exit {done.returncode}, peak {child:,.0f} MB")
    print("\n".join(f"  {line}" for line in lines + errors))
    return {"seconds": elapsed, "bytes": out.stat().st_size, "check_seconds": checked}


def bench_plot(args) -> dict:
    from swarmshape.shows.render import RenderShow
    from swarmshape.viz.show_plots import validation_plots

    figures = {}
    for drones in args.plot_drones:
        times, frames, names = carpet_and_crossers(drones, args.minutes)
        show = show_from_frames(names, times, frames)
        del frames
        check = check_show(show)
        started = time.perf_counter()
        pdf = validation_plots(RenderShow(show, (None,) * show.n_drones), check, "stats,pos,vel,drift,nn", 4)
        elapsed = time.perf_counter() - started
        print(f"plot: {drones:,} drones x {args.minutes:g} min: {elapsed:.1f} s, PDF {len(pdf) / 1e6:.2f} MB; "
              f"peak {peak_mb():,.0f} MB")
        figures[drones] = {"seconds": elapsed, "bytes": len(pdf)}
    return figures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=22580)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--render-drones", type=int, default=16000)
    parser.add_argument("--folder", type=Path, default=Path("runs/bench-check-show"))
    parser.add_argument("--skip-check", action="store_true")
    parser.add_argument("--skip-render", action="store_true")
    parser.add_argument("--plot-drones", type=int, nargs="+", default=[2000, 16000])
    parser.add_argument("--skip-plot", action="store_true")
    args = parser.parse_args(argv)
    args.folder.mkdir(parents=True, exist_ok=True)
    figures = {}
    if not args.skip_check:
        figures["check"] = bench_check(args)
    if not args.skip_render:
        figures["render"] = bench_render(args)
    if not args.skip_plot:
        figures["plot"] = bench_plot(args)
    return figures


if __name__ == "__main__":
    main()
