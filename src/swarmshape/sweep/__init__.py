"""Sweeps: Monte Carlo and parameter studies over seeds and scenario values, on Dask.

``plan = SweepPlan("exp1", parse_seeds("0:200"), parse_grid(["control.law=paper,braking"]))``,
``plan.validate()``, then ``execute(plan, "out/study")`` (a LocalCluster, or ``scheduler=ADDRESS``)
writes one row per run to ``out/study/rows/`` as runs finish and the table to
``out/study/results.parquet``; ``write_report("out/study")`` draws the figures. Started again, the
same plan runs only what is missing.
"""

from swarmshape.sweep.execute import SweepOutcome, execute, execute_serial
from swarmshape.sweep.plan import RunSpec, SweepError, SweepPlan, parse_grid, parse_seeds, plan_from_file
from swarmshape.sweep.report import write_report
from swarmshape.sweep.rows import METRICS, run_row

__all__ = ["METRICS", "RunSpec", "SweepError", "SweepOutcome", "SweepPlan", "execute", "execute_serial",
           "parse_grid", "parse_seeds", "plan_from_file", "run_row", "write_report"]
