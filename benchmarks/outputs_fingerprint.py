"""Fingerprint the outputs of the paper's experiments and a streamed run, to prove a refactor changed nothing.

    python benchmarks/outputs_fingerprint.py --write benchmarks/outputs_fingerprint.json   # before
    python benchmarks/outputs_fingerprint.py --check benchmarks/outputs_fingerprint.json   # after

Runs, through the CLI as a user would: Experiments 1 and 2 (built in), ``scenarios/exp3-drone-loss.toml``,
``scenarios/exp4-leader-failover.toml`` (full length), and Experiment 1 at 2,000 drones for 2 s, which streams
its histories to ``trajectories.h5`` (the library's rule from 2,000 drones); also Experiment 1 under the paper's law, Experiment 2 with safe (CAPT)
transitions and ``show16k`` at 400 drones for 12 s (a safe transition, keeping by squared distance). For each it hashes (SHA-256)
every array of ``trajectories.npz`` / ``trajectories.h5`` and of the tidy table (CSV bytes, or the Parquet
columns), and ``summary.json`` without the wall-clock fields (``wall_time_s``, ``assignment_solve_ms``).
``--check`` exits 1 naming every output that differs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RUNS = {
    "exp1": ["exp1"],
    "exp2": ["exp2"],
    "exp3": [str(ROOT / "scenarios" / "exp3-drone-loss.toml")],
    "exp4": [str(ROOT / "scenarios" / "exp4-leader-failover.toml")],
    "exp1-2000-streamed": ["exp1", "--set", "swarm.n_drones=2000", "--set", "duration_s=2.0"],
    "exp1-paper-law": ["exp1", "--set", "control.law=paper", "--set", "duration_s=20.0"],
    "exp2-safe": ["exp2", "--set", "assignment.transition=safe"],
    "show16k-400": ["show16k", "--set", "swarm.n_drones=400", "--set", "formations.grid.columns=20",
                    "--set", "duration_s=12.0"],
}
WALL_CLOCK = ("wall_time_s", "assignment_solve_ms")


def _digest(array) -> str:
    array = np.ascontiguousarray(np.asarray(array))
    return hashlib.sha256(str(array.dtype).encode() + str(array.shape).encode() + array.tobytes()).hexdigest()


def fingerprint(out: Path) -> dict:
    """Hashes of one run folder's outputs."""
    prints = {}
    summary = json.loads((out / "summary.json").read_text())
    for key in WALL_CLOCK:
        summary.pop(key, None)
    prints["summary.json"] = hashlib.sha256(json.dumps(summary, sort_keys=True).encode()).hexdigest()
    if (out / "trajectories.npz").exists():
        with np.load(out / "trajectories.npz") as arrays:
            prints.update({f"npz:{k}": _digest(arrays[k]) for k in sorted(arrays.files)})
    if (out / "trajectories.h5").exists():
        import h5py

        datasets = {}
        with h5py.File(out / "trajectories.h5", "r") as handle:
            handle.visititems(lambda name, item: datasets.update({name: _digest(item[()])})
                              if isinstance(item, h5py.Dataset) else None)
        prints.update({f"h5:{k}": v for k, v in sorted(datasets.items())})
    if (out / "trajectories.csv").exists():
        prints["trajectories.csv"] = hashlib.sha256((out / "trajectories.csv").read_bytes()).hexdigest()
    if (out / "trajectories.parquet").exists():
        import pyarrow.parquet as pq

        table = pq.read_table(out / "trajectories.parquet")
        prints.update({f"parquet:{c}": _digest(table[c].to_numpy()) for c in table.column_names})
    return prints


def run_all() -> dict:
    from swarmshape.cli import main

    prints = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in RUNS.items():
            out = Path(tmp) / name
            status = main(["run", *args, "--out", str(out), "--quiet", "--no-figures"])
            if status != 0:
                raise SystemExit(f"{name}: swarmshape run exited {status}")
            prints[name] = fingerprint(out)
            print(f"{name}: {len(prints[name])} outputs hashed", file=sys.stderr)
    return prints


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, help="write the fingerprints to this JSON file")
    group.add_argument("--check", type=Path, help="compare with the fingerprints in this JSON file")
    args = parser.parse_args()
    prints = run_all()
    if args.write:
        args.write.write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.write}")
        return 0
    expected = json.loads(args.check.read_text())
    differ = [f"{run}/{output}" for run in sorted(set(expected) | set(prints))
              for output in sorted(set(expected.get(run, {})) | set(prints.get(run, {})))
              if expected.get(run, {}).get(output) != prints.get(run, {}).get(output)]
    for item in differ:
        print(f"differs: {item}")
    count = sum(len(v) for v in prints.values())
    print(f"{count - len(differ)} of {count} outputs bit-identical" if not differ else f"{len(differ)} outputs differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
