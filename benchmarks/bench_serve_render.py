"""Skybrush Studio's export of a large show through `swarmshape serve` (`operations/render`), as the plugin sends it.

Run:  python benchmarks/bench_serve_render.py [--drones 16000] [--minutes 10] [--fps 4] [--lights 60]
                                              [--output skyc] [--mode production] [--repeats 2]
                                              [--workers W] [--folder runs/bench-serve-render]

Builds the body the plugin's ``export()`` (``sbstudio/api/studio.py``) posts for a show of
``--drones`` drones over ``--minutes`` minutes: every drone's trajectory as version 2 (base64 of
little-endian float32 ``t, x, y, z`` samples at ``--fps``, the plugin's default), a light program of
``--lights`` points (``[t, [r, g, b], is_fade]``, half of them fades), the validation settings and
cues, gzip-compressed as the plugin's ``base.py`` does (``gzip.compress``, level 9). The flight is
the sphere-torus morph of ``bench_check_show.py`` (a sphere shell, radius 180 m, that becomes a
torus and back every 5 minutes while turning; matched by squared distance, so the drones stay
apart). The body is kept in ``--folder`` and reused.

Then starts ``swarmshape serve`` (its defaults: a worker per core, the cores shared out as threads;
``--workers W`` to choose) and posts the body ``--repeats`` times to
``operations/render`` with ``output: {format, mode}`` (timed from the first byte sent to the last
byte of the answer), and reports per request the wall time, the answer's size and its
``X-Swarmshape-Show-Check`` verdict; at the end the peak resident memory (VmHWM) of the server
process and of its workers. The answer is checked: a .skyc read back by our reader has every drone
by name, and its curves are within 5 cm (production; draft: 1 mm, rounding) of the samples sent,
at every sample of 500 drones spread over the show.
"""

from __future__ import annotations

import argparse
import base64
import gzip
import json
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_serve import peak_mb, start_server  # noqa: E402


def morph(drones: int):
    """``state(t) -> positions (N, 3)`` of the sphere-torus morph, m."""
    from swarmshape.model.formations import sphere_formation, torus_formation

    from swarmshape import assign

    sphere = sphere_formation(drones, radius_m=180.0).offsets
    torus = torus_formation(drones, radius_m=160.0, tube_radius_m=70.0).offsets
    torus = torus[assign(sphere, torus, objective="sum_squared").slot_of]
    centre = np.array([0.0, 0.0, 200.0])

    def state(t):
        blend = 0.5 - 0.5 * np.cos(2 * np.pi * t / 300.0)
        angle = 0.02 * t
        rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
        return centre + ((1 - blend) * sphere + blend * torus) @ rotation.T

    return state


def samples(drones: int, minutes: float, fps: float):
    """(times (T,) float32 s, positions (T, N, 3) float32 m)."""
    times = (np.arange(int(round(minutes * 60 * fps)) + 1) / fps).astype(np.float32)
    state = morph(drones)
    positions = np.empty((times.size, drones, 3), np.float32)
    for k, t in enumerate(times):
        positions[k] = state(float(t))
    return times, positions


def light_program(index: int, count: int, end_s: float) -> list:
    times = np.round(np.linspace(0.0, end_s, count), 3)
    return [[float(t), [(37 * index + 11 * k) % 256, (91 * k) % 256, (13 * index) % 256], bool(k % 2)]
            for k, t in enumerate(times)]


def plugin_body(args) -> bytes:
    """The gzip'd JSON of the plugin's render request (module docstring), built drone by drone."""
    times, positions = samples(args.drones, args.minutes, args.fps)
    head = {"version": 1, "environment": {"type": "outdoor"},
            "settings": {"cues": {"version": 1, "items": []},
                         "validation": {"maxAltitude": 400.0, "maxVelocityXY": 10.0, "maxVelocityZ": 2.0,
                                        "maxVelocityZUp": 2.0, "minDistance": 3.0, "minNavAltitude": 2.5}}}
    parts = ['{"input": {"format": "json", "data": ', json.dumps(head)[:-1], ', "swarm": {"drones": [']
    table = np.empty((times.size, 4), "<f4")
    table[:, 0] = times
    for i in range(args.drones):
        table[:, 1:] = positions[:, i]
        trajectory = {"version": 2, "points": base64.b64encode(table.tobytes()).decode("ascii")}
        lights = {"version": 1, "data": light_program(i, args.lights, float(times[-1]))}
        drone = {"type": "generic", "settings": {"name": f"Drone {i + 1}", "lights": lights, "trajectory": trajectory}}
        parts.append(("" if i == 0 else ", ") + json.dumps(drone))
    parts.append(']}, "meta": {"title": "bench_serve_render"}, "media": {}}}, ')
    parts.append(json.dumps({"output": {"format": args.output, "mode": args.mode}})[1:])
    text = "".join(parts).encode()
    del parts
    print(f"body: {len(text) / 1e6:,.0f} MB of JSON, ", end="", flush=True)
    started = time.perf_counter()
    body = gzip.compress(text)
    print(f"{len(body) / 1e6:,.0f} MB gzip'd (level 9, {time.perf_counter() - started:.0f} s)")
    return body


def check_answer(args, answer: bytes, folder: Path) -> str:
    from swarmshape.shows import read_skyc

    if args.output != "skyc":
        return f"{args.output} answer, {len(answer) / 1e6:.1f} MB (not read back)"
    path = folder / "answer.skyc"
    path.write_bytes(answer)
    show = read_skyc(path)
    assert show.n_drones == args.drones and show.names[0] == "Drone 1", (show.n_drones, show.names[:2])
    times, positions = samples(args.drones, args.minutes, args.fps)
    chosen = np.linspace(0, args.drones - 1, min(500, args.drones)).astype(int)
    written = show.positions_at(times.astype(float), chosen)  # (D, T, 3)
    worst = float(np.linalg.norm(written - positions[:, chosen].transpose(1, 0, 2), axis=2).max())
    bound = 0.05 if args.mode == "production" else 0.001
    assert worst <= bound + 1e-6, worst
    return (f"{show.n_drones:,} drones, {show.n_keypoints:,} keypoints, worst distance from the samples "
            f"{worst * 100:.2f} cm over {chosen.size} drones (bound {bound * 100:g} cm)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drones", type=int, default=16000)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=4.0)
    parser.add_argument("--lights", type=int, default=60)
    parser.add_argument("--output", default="skyc", choices=("skyc", "csv"))
    parser.add_argument("--mode", default="production", choices=("production", "draft"))
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--workers", type=int, default=None, help="default: the server's (one per core)")
    parser.add_argument("--folder", type=Path, default=Path("runs/bench-serve-render"))
    args = parser.parse_args(argv)
    args.folder.mkdir(parents=True, exist_ok=True)
    cached = args.folder / f"body-{args.drones}x{args.minutes:g}min-{args.fps:g}fps-{args.lights}lights-" \
                           f"{args.output}-{args.mode}.json.gz"
    if not cached.exists():
        cached.write_bytes(plugin_body(args))
    size = cached.stat().st_size
    print(f"render of {args.drones:,} drones x {args.minutes:g} min at {args.fps:g} samples/s, {args.lights} light "
          f"points each: {size / 1e6:,.0f} MB gzip'd body ({cached})")
    server, root = start_server([] if args.workers is None else ["--workers", str(args.workers)])
    try:
        for repeat in range(args.repeats):
            with open(cached, "rb") as body:
                request = urllib.request.Request(root + "operations/render", data=body, method="POST", headers={
                    "Content-Type": "application/json", "Content-Encoding": "gzip", "Content-Length": str(size)})
                started = time.perf_counter()
                with urllib.request.urlopen(request, timeout=1200) as response:
                    answer = response.read()
                    verdict = response.headers.get("X-Swarmshape-Show-Check", "")
                elapsed = time.perf_counter() - started
            print(f"  request {repeat + 1}: {elapsed:.1f} s (target <= 30 s), answer {len(answer) / 1e6:.1f} MB; "
                  f"check: {verdict[:160]}")
        print(f"  answer: {check_answer(args, answer, args.folder)}")
        with open(f"/proc/{server.pid}/task/{server.pid}/children") as children:
            workers = [int(c) for c in children.read().split()]
        print(f"  peak memory: server {peak_mb(server.pid):,.0f} MB, workers "
              + ", ".join(f"{peak_mb(w):,.0f} MB" for w in workers))
    finally:
        server.terminate()
        server.wait(30)


if __name__ == "__main__":
    main()
