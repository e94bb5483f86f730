"""``swarmshape sweep-report OUT``: figures and a Markdown table from a sweep's ``results.parquet``.

The sweep's plotting edge (like :mod:`swarmshape.viz.plotting` for one run, the only other module
that imports matplotlib):

* ``distributions.png`` — box plots of the main metrics, one box per grid cell;
* ``separation_violation.png`` — the share of runs with a pair closer than the safety distance,
  per cell, with its 95 % Wilson interval;
* ``<metric>_vs_<key>.png`` — for each numeric grid key, the median and quartiles of the main
  metrics against its value (one line per combination of the other keys);
* ``report.md`` — a table per cell of the same numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from swarmshape.analysis import cell_label, cell_statistics, cells, numeric_keys, param_keys

__all__ = ["write_report", "REPORT_METRICS"]

REPORT_METRICS = ["last_phase_assembled_s", "min_separation_m", "close_pairs", "total_path_length_m",
                  "solve_ms_mean", "max_tilt_deg"]
LABELS = {"last_phase_assembled_s": "assembly time (last phase), s", "min_separation_m": "closest approach, m",
          "close_pairs": "pairs closer than the safety distance", "total_path_length_m": "total path length, m",
          "solve_ms_mean": "mean KM solve, ms", "max_tilt_deg": "largest tilt, deg"}


def _load(out_dir):
    import pyarrow.parquet as pq

    table = pq.read_table(Path(out_dir) / "results.parquet")
    return {name: table.column(name).to_pylist() for name in table.column_names}


def _finite(values):
    return [v for v in values if v is not None and np.isfinite(v)]


def _distributions(rows, keys, groups, path):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    labels = [cell_label(keys, cell).replace(", ", "\n") for cell in groups]
    for ax, metric in zip(axes.flat, REPORT_METRICS):
        data = [_finite([rows[metric][i] for i in index if rows["error"][i] is None]) or [np.nan]
                for index in groups.values()]
        ax.boxplot(data, showfliers=True)
        for k, index in enumerate(groups.values(), start=1):
            missing = sum(not _finite([rows[metric][i]]) for i in index)
            if missing:
                ax.annotate(f"no value: {missing}/{len(index)}", (k, 0.02), xycoords=("data", "axes fraction"),
                            ha="center", fontsize=7, color="tab:red")
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.set_title(LABELS[metric], fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{len(rows['run_id'])} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _violations(statistics, safety_m, path):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(statistics)), 4))
    p = np.array([s["p_violation"] for s in statistics], dtype=float)
    low = np.array([s["p_violation_ci"][0] for s in statistics])
    high = np.array([s["p_violation_ci"][1] for s in statistics])
    x = np.arange(len(statistics))
    ax.bar(x, 100 * p, color="tab:red", alpha=0.6)
    ax.errorbar(x, 100 * p, yerr=[100 * (p - low), 100 * (high - p)], fmt="none", ecolor="k", capsize=4)
    for k, s in enumerate(statistics):
        ax.text(k, 100 * s["p_violation_ci"][1] + 1, f"{s['violations']}/{s['runs'] - s['failed']}", ha="center", fontsize=8)
    ax.set_xticks(x, [s["cell"].replace(", ", "\n") for s in statistics], fontsize=7)
    ax.set_ylabel("runs with a pair closer than the safety distance, %")
    ax.set_title(f"separation < {safety_m:g} m: share of runs with 95 % Wilson interval", fontsize=9)
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _against(rows, keys, key, out_dir):
    import matplotlib.pyplot as plt

    others = [k for k in keys if k != key]
    written = []
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, metric in zip(axes, ["last_phase_assembled_s", "min_separation_m", "total_path_length_m"]):
        for cell, index in cells(rows, others).items():
            by_value: dict = {}
            for i in index:
                if rows["error"][i] is None and rows[metric][i] is not None and np.isfinite(rows[metric][i]):
                    by_value.setdefault(float(rows[key][i]), []).append(rows[metric][i])
            xs = sorted(by_value)
            if not xs:
                continue
            q1, median, q3 = np.array([np.percentile(by_value[x], [25, 50, 75]) for x in xs]).T
            ax.plot(xs, median, "o-", label=cell_label(others, cell))
            ax.fill_between(xs, q1, q3, alpha=0.2)
        ax.set_xlabel(key.removeprefix("param."))
        ax.set_ylabel(LABELS[metric])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(out_dir) / f"metrics_vs_{key.removeprefix('param.').replace('.', '_')}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written


def _markdown(statistics, safety_m) -> str:
    head = ("| cell | runs | failed | P(pair < {s:g} m) [95 % CI] | assembly s, median [IQR] | closest m, median "
            "[IQR] | path km, median |").format(s=safety_m)
    lines = [head, "|---|---|---|---|---|---|---|"]

    def fmt(entry, scale=1.0, digits=2):
        if entry["median"] is None:
            return "—"
        return f"{entry['median'] * scale:.{digits}f} [{entry['q1'] * scale:.{digits}f}, {entry['q3'] * scale:.{digits}f}]"

    for s in statistics:
        low, high = s["p_violation_ci"]
        path = s["total_path_length_m"]["median"]
        path = "—" if path is None else f"{path / 1e3:.1f}"
        never = s["runs"] - s["failed"] - s["last_phase_assembled_s"]["count"]
        lines.append(f"| {s['cell']} | {s['runs']} | {s['failed']} | {100 * s['p_violation']:.1f} % "
                     f"[{100 * low:.1f}, {100 * high:.1f}] | {fmt(s['last_phase_assembled_s'])} (never: {never}) | "
                     f"{fmt(s['min_separation_m'])} | {path} |")
    return "\n".join(lines) + "\n"


def write_report(out_dir) -> list[Path]:
    """Write the figures and ``report.md`` into ``out_dir``; returns the paths written."""
    out_dir = Path(out_dir)
    rows = _load(out_dir)
    if not rows or not rows.get("run_id"):
        raise ValueError(f"{out_dir}: results.parquet has no rows")
    keys = param_keys(rows)
    groups = cells(rows, keys)
    statistics = cell_statistics(rows, keys, REPORT_METRICS)
    safety_m = _safety_distance(rows)
    written = [out_dir / "distributions.png", out_dir / "separation_violation.png"]
    _distributions(rows, keys, groups, written[0])
    _violations(statistics, safety_m, written[1])
    for key in numeric_keys(rows, keys):
        written += _against(rows, keys, key, out_dir)
    report = out_dir / "report.md"
    report.write_text(f"# Sweep report ({len(rows['run_id'])} runs)\n\n" + _markdown(statistics, safety_m))
    written.append(report)
    return written


def _safety_distance(rows) -> float:
    for text in rows.get("summary_json", []):
        if text:
            return float(json.loads(text)["safety_distance_m"])
    return float("nan")
