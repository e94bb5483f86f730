"""Where a sweep's rows live: one Parquet file per finished run, then one consolidated table.

``OUT/rows/<run_id>.parquet`` is written atomically (a temporary file renamed into place) the
moment a run's row arrives, so an interrupted sweep leaves only whole rows, a run is never stored
twice (its id is its file name), and a restart sees exactly which runs are missing.
``OUT/results.parquet`` is the table of the plan's rows in plan order, rebuilt from the row files.
"""

from __future__ import annotations

import json
from pathlib import Path

from swarmshape.io import write_atomic

__all__ = ["RowStore"]


class RowStore:
    def __init__(self, out_dir):
        self.out = Path(out_dir)
        self.rows_dir = self.out / "rows"
        self.rows_dir.mkdir(parents=True, exist_ok=True)

    def done_ids(self) -> set[str]:
        return {p.stem for p in self.rows_dir.glob("*.parquet")}

    def write(self, row: dict) -> Path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist([row])
        return write_atomic(self.rows_dir / f"{row['run_id']}.parquet", lambda handle: pq.write_table(table, handle))

    def table(self, run_ids=None):
        """The rows (of ``run_ids``, in that order, if given) as one pyarrow Table."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        done = self.done_ids()
        ids = sorted(done) if run_ids is None else [i for i in run_ids if i in done]
        tables = [pq.read_table(self.rows_dir / f"{i}.parquet") for i in ids]
        if not tables:
            return pa.table({})
        return pa.concat_tables(tables, promote_options="permissive")

    def consolidate(self, run_ids):
        """Write ``results.parquet`` (the rows of ``run_ids`` in that order); returns (path, table)."""
        import pyarrow.parquet as pq

        table = self.table(run_ids)
        path = write_atomic(self.out / "results.parquet", lambda handle: pq.write_table(table, handle))
        return path, table

    def write_plan(self, plan) -> None:
        data = {"scenario": plan.scenario, "seeds": list(plan.seeds), "grid": [[k, list(v)] for k, v in plan.grid],
                "overrides": list(plan.overrides), "label": plan.label}
        text = (json.dumps(data, indent=2) + "\n").encode()
        write_atomic(self.out / "sweep.json", lambda handle: handle.write(text))
