"""``swarmshape view RUN_DIR``: one self-contained HTML file that plays a run in 3-D.

The page works offline from ``file://`` (no server, no CDN): three.js (r170, MIT, vendored from
npm's ``three`` package in ``vendor/``) and the run's data are inlined. Drones are one WebGL
``Points`` object, not one object per drone.

Data layout (what :func:`encode_track` writes and the page decodes): positions are quantised to
int16 against the run's bounding box, per axis ``q = round((x − low) / step) − 32767`` with
``step = (high − low) / 65534`` (so the error is at most ``step / 2``, shown in the viewer;
``−32768`` marks "no value", e.g. a drone without a slot); then, per drone and axis, the
difference to the previous frame (mod 2¹⁶), its bytes split into a low and a high plane, and
gzip. Smooth flight makes the differences small, so a 16,000-drone show compresses several-fold;
the page undoes it with the browser's ``DecompressionStream``.
"""

from __future__ import annotations

import base64
import gzip
from pathlib import Path

import numpy as np

from swarmshape.io import to_json, write_atomic
from swarmshape.io import load_run

__all__ = ["write_viewer", "quantisation", "swarm_radius", "encode_track", "decode_track"]

_HERE = Path(__file__).resolve().parent
MISSING = -32768
BLOCK_FRAMES = 64


def quantisation(run) -> tuple[np.ndarray, np.ndarray]:
    """(low (3,), step (3,)) in m: the bounding box of every position and slot of the run."""
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    for start in range(0, run.n_frames, BLOCK_FRAMES):
        for array in (run.position, run.slot_position):
            block = np.asarray(array[start:start + BLOCK_FRAMES], float).reshape(-1, 3)
            finite = block[np.isfinite(block).all(axis=1)]
            if finite.size:
                low, high = np.minimum(low, finite.min(axis=0)), np.maximum(high, finite.max(axis=0))
    low = np.where(np.isfinite(low), low, 0.0)
    high = np.where(np.isfinite(high), high, 1.0)
    return low, np.maximum(high - low, 1e-6) / 65534


def _quantise(block, low, step):
    q = np.round((block - low) / step) - 32767
    return np.where(np.isfinite(q), np.clip(q, -32767, 32767), MISSING).astype(np.int16)


def encode_track(array, low, step, n_frames) -> bytes:
    """gzip of the byte planes of the frame-to-frame differences of the int16 quantised
    ``array`` (T, N, 3) (or (T, N) integers when ``low`` is None: stored as they are)."""
    previous = None
    planes = []
    for start in range(0, n_frames, BLOCK_FRAMES):
        block = np.asarray(array[start:start + BLOCK_FRAMES])
        q = block.astype(np.int16) if low is None else _quantise(block.astype(float), low, step)
        q = q.reshape(q.shape[0], -1).view(np.uint16)
        first = q[:1] - (previous if previous is not None else 0)
        delta = np.concatenate([first, np.diff(q, axis=0)]).astype(np.uint16)  # wraps mod 2^16
        previous = q[-1:]
        planes.append(delta)
    delta = np.concatenate(planes).reshape(-1)
    as_bytes = delta.view(np.uint8).reshape(-1, 2)
    return gzip.compress(np.concatenate([as_bytes[:, 0], as_bytes[:, 1]]).tobytes(), compresslevel=6, mtime=0)


def decode_track(data: bytes, shape, low=None, step=None) -> np.ndarray:
    """The inverse of :func:`encode_track` (what the page does), for tests: float positions (NaN
    for missing) or int16 values."""
    raw = np.frombuffer(gzip.decompress(data), np.uint8)
    half = raw.size // 2
    delta = (raw[:half].astype(np.uint16) | (raw[half:].astype(np.uint16) << 8)).reshape(shape[0], -1)
    q = np.cumsum(delta, axis=0, dtype=np.uint16).view(np.int16).reshape(shape)
    if low is None:
        return q
    return np.where(q == MISSING, np.nan, low + (q.astype(float) + 32767) * step)


def _lost_frame(run) -> list[int]:
    """Per drone, the first frame it is not alive (-1: never lost)."""
    lost = np.full(run.n_drones, -1)
    for start in range(0, run.n_frames, BLOCK_FRAMES):
        alive = np.asarray(run.alive[start:start + BLOCK_FRAMES])
        fresh = (lost < 0) & ~alive.all(axis=0)
        lost[fresh] = start + np.argmax(~alive[:, fresh], axis=0)
    return lost.tolist()


def swarm_radius(run) -> float:
    """m: the swarm's typical size — the median over 20 frames of the largest distance from the
    leader (the viewer's default zoom when it follows the leader)."""
    sizes = []
    for k in np.unique(np.linspace(0, run.n_frames - 1, 20).astype(int)):
        position = np.asarray(run.position[k], float)
        leader = max(int(run.leader_id[k]), 0)
        sizes.append(float(np.nanmax(np.linalg.norm(position - position[leader], axis=1))))
    return float(np.median(sizes)) if sizes else 1.0


def _meta(run, low, step) -> dict:
    summary = run.summary
    safety = summary.get("safety", {})
    return {
        "scenario": summary.get("scenario", run.path.name), "droneCount": run.n_drones, "frameCount": run.n_frames,
        "times": [round(float(t), 6) for t in run.time], "low": low.tolist(), "step": step.tolist(),
        "precisionM": float(step.max() / 2), "leader": run.leader_id.tolist(),
        "formation": run.formation_index.tolist(), "formationNames": run.formation_names,
        "lostFrame": _lost_frame(run), "phases": summary.get("phases", []), "faults": summary.get("faults", []),
        "transitions": summary.get("transitions", []), "closePairs": safety.get("closest_pairs", []),
        "swarmRadius": swarm_radius(run),
        "safetyDistance": summary.get("safety_distance_m"), "minSeparation": summary.get("min_separation_m"),
    }


def write_viewer(run_dir, out=None) -> Path:
    """Write ``RUN_DIR/viewer.html`` (or ``out``) for the run in ``run_dir``; returns its path."""
    run = load_run(run_dir)
    low, step = quantisation(run)
    tracks = {
        "positions": encode_track(run.position, low, step, run.n_frames),
        "slots": encode_track(run.slot_position, low, step, run.n_frames),
        "slotOf": encode_track(run.slot_of, None, None, run.n_frames),
    }
    template = (_HERE / "template.html").read_text()
    three = _classic_three((_HERE / "vendor" / "three.module.min.js").read_text())
    blobs = "\n".join(f'<script type="application/octet-stream" id="data-{name}">{base64.b64encode(data).decode()}</script>'
                      for name, data in tracks.items())
    meta = to_json(_meta(run, low, step)).replace("</", "<\\/")
    page = template.replace("/*THREE*/", three).replace("/*META*/", meta).replace("<!--DATA-->", blobs)
    target = Path(out) if out is not None else Path(run_dir) / "viewer.html"
    return write_atomic(target, lambda handle: handle.write(page.encode()))


def _classic_three(module_source: str) -> str:
    """three.module.min.js as a classic script defining ``window.THREE``: its trailing
    ``export{a as B,...}`` becomes an object (module scripts do not load from file://)."""
    head, _, tail = module_source.rpartition("export{")
    names = tail.rstrip().rstrip(";").rstrip("}")
    pairs = [item.split(" as ") if " as " in item else (item, item) for item in names.split(",")]
    body = ",".join(f"{public.strip()}:{local.strip()}" for local, public in pairs)
    return f"(function(){{{head}\nwindow.THREE={{{body}}};}})();"
