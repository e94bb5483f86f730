"""Files of a run: atomic writes, strict JSON (and large JSON read as a stream), the trajectory tables, and
reading a run folder back.

Edge code: the core packages (assignment, model, sim, safety, analysis) never import this.
"""

from swarmshape.io.atomic import write_atomic
from swarmshape.io.json_stream import CHUNK_BYTES, JSONStreamError, ReadAhead, read_json_stream
from swarmshape.io.jsonable import finite_or_null, numpy_scalar, to_json
from swarmshape.io.run_folder import PARTIAL_SUFFIX, holds_a_run, publish, staging_folder
from swarmshape.io.runs import RunFiles, RunReadError, load_run
from swarmshape.io.trajectories import (CSV_MAX_ROWS, TABLE_COLUMNS, write_csv_table, write_parquet_table, write_summary,
                                        write_trajectories)

__all__ = ["write_atomic", "CHUNK_BYTES", "JSONStreamError", "ReadAhead", "read_json_stream", "finite_or_null",
           "numpy_scalar", "to_json", "PARTIAL_SUFFIX", "holds_a_run", "publish", "staging_folder", "RunFiles",
           "RunReadError", "load_run",
           "CSV_MAX_ROWS", "TABLE_COLUMNS", "write_csv_table", "write_parquet_table", "write_summary", "write_trajectories"]
