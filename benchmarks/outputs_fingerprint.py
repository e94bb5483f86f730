"""Fingerprint the outputs of the paper's experiments and a streamed run, to prove a refactor changed nothing.

    python benchmarks/outputs_fingerprint.py --write benchmarks/outputs_fingerprint.json   # before
    python benchmarks/outputs_fingerprint.py --check benchmarks/outputs_fingerprint.json   # after

The committed baseline was taken on the code with the thrust cone as the default (after the
sub-package re-layout, which it proved bit-identical: 144 of 144 against the baseline before it).

Runs, through the CLI as a user would: Experiments 1 and 2 (built in), ``scenarios/exp3-drone-loss.toml``,
``scenarios/exp4-leader-failover.toml`` (full length), and Experiment 1 at 2,000 drones for 2 s, which streams
its histories to ``trajectories.h5`` (the library's rule from 2,000 drones); also Experiment 1 under the paper's law, Experiment 2 with safe (CAPT)
transitions and ``show16k`` at 400 drones for 12 s (a safe transition, keeping by squared distance). For each it hashes (SHA-256)
every array of ``trajectories.npz`` / ``trajectories.h5`` and of the tidy table (CSV bytes, or the Parquet
columns), and ``summary.json`` without the wall-clock fields (``wall_time_s``, ``assignment_solve_ms``).
``--check`` exits 1 naming every output that differs (outputs the baseline does not have are listed, not
compared). ``--set KEY=VALUE`` adds an override to every run: ``--set dynamics.thrust_cone=false`` checks
that the model from before the thrust cone is still there bit for bit.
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


def run_all(extra_sets=()) -> dict:
    from swarmshape.cli import main

    prints = {}
    extra = [item for key_value in extra_sets for item in ("--set", key_value)]
    with tempfile.TemporaryDirectory() as tmp:
        for name, args in RUNS.items():
            out = Path(tmp) / name
            status = main(["run", *args, *extra, "--out", str(out), "--quiet", "--no-figures"])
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
    parser.add_argument("--set", dest="extra_sets", action="append", default=[], metavar="KEY=VALUE",
                        help="an override for every run (e.g. dynamics.thrust_cone=false: the model before the cone)")
    args = parser.parse_args()
    prints = run_all(args.extra_sets)
    if args.write:
        args.write.write_text(json.dumps(prints, indent=1, sort_keys=True) + "\n")
        print(f"wrote {args.write}")
        return 0
    expected = json.loads(args.check.read_text())
    differ = [f"{run}/{output}" for run in sorted(expected) for output in sorted(expected[run])
              if expected[run][output] != prints.get(run, {}).get(output)]
    added = [f"{run}/{output}" for run in sorted(prints) for output in sorted(prints[run])
             if output not in expected.get(run, {})]
    for item in differ:
        print(f"differs: {item}")
    for item in added:
        print(f"new output (not in the baseline, not compared): {item}")
    count = sum(len(v) for v in expected.values())
    print(f"{count - len(differ)} of {count} outputs bit-identical" if not differ else f"{len(differ)} outputs differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
