"""The campaign table: columns, CSV journal, resume and integrity checks, table comparison."""
from __future__ import annotations

from typing import TYPE_CHECKING

import csv
import math
import os
from pathlib import Path

import numpy as np

from dampc_drake import schema

CSV_NAME = "campaign.csv"
KEY_COLUMNS = ("sample", "controller")
#: per row: hash of the spec (without n_samples), the sample index and its parameters and the
#: controller; resume refuses a table whose rows do not match the spec being run
HASH_COLUMN = "input_hash"
RESULT_COLUMNS = ("status", "error")
METRIC_COLUMNS = (
    "success", "position_rmse_m", "position_rmse_x_m", "position_rmse_y_m", "position_rmse_z_m",
    "min_obstacle_clearance_m", "collided", "estimate_rmse_N", "mean_total_thrust_N", "bound_max_ratio",
    "solves", "solver_failures", "solve_time_median_ms", "solve_time_max_ms", "wall_time_s", "realtime_factor",
    "fallback_fraction", "cold_restarts", "time_inside_margin_s", "vehicle_radius_m",
)
#: columns that depend on the machine's speed (excluded when comparing tables)
WALL_COLUMNS = ("solve_time_median_ms", "solve_time_max_ms", "wall_time_s", "realtime_factor")
STATUSES = ("ok", "solver_failed", "failed")
FAILED_SOLVE_CODE = 3  # core.control.mpc.STATUS_CODES: >= 3 is "failed" / "unsafe_state"

if TYPE_CHECKING:
    from .spec import CampaignSpec



def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return repr(float(v)) if math.isfinite(v) else ""
    return str(v)


def read_table(path) -> list:
    """Rows (dicts of strings) of a campaign.csv; incomplete or corrupt lines are dropped
    (``check_table`` reports them by line number)."""
    return check_table(path)[0]


def check_table(path, spec: "CampaignSpec | None" = None) -> tuple:
    """(rows, problems) of a campaign.csv: ``problems`` lists ``"line N: reason"`` for each line
    dropped (wrong cell count, bad sample / controller / status / number). With ``spec``, a row
    whose ``input_hash`` differs from the spec's raises ValueError (the table is another campaign's).
    """
    path = Path(path)
    if not path.exists():
        return [], []
    with path.open(newline="", errors="replace") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except (StopIteration, csv.Error):
            return [], []
        rows, problems = [], []
        while True:
            try:
                r = next(reader)
            except StopIteration:
                break
            except csv.Error as exc:
                problems.append(f"line {reader.line_num}: {exc}")
                continue
            line = reader.line_num
            if len(r) != len(header):
                problems.append(f"line {line}: {len(r)} cells, expected {len(header)}")
                continue
            row = dict(zip(header, r))
            why = _row_problem(row, spec)
            if why:
                problems.append(f"line {line}: {why}")
                continue
            if spec is not None and HASH_COLUMN in row:
                i, c = int(row["sample"]), row["controller"]
                if i < spec.n_samples and row[HASH_COLUMN] != spec.row_hash(i, c):
                    raise ValueError(f"{path.name} line {line} was made by a different spec, seed or sample "
                                     f"(input_hash differs); use another --out to start a new campaign")
            rows.append(row)
    return rows, problems


def _row_problem(row: dict, spec) -> str:
    if not row.get("sample", "").isdigit():
        return f"bad sample {schema.short_repr(row.get('sample'))}"
    if row.get("status") not in STATUSES:
        return f"bad status {schema.short_repr(row.get('status'))}"
    if spec is not None and row.get("controller") not in spec.controllers:
        return f"bad controller {schema.short_repr(row.get('controller'))}"
    for k in ("position_rmse_m", "min_obstacle_clearance_m", "wall_time_s"):
        v = row.get(k, "")
        if v != "":
            try:
                float(v)
            except ValueError:
                return f"bad number in {k} ({schema.short_repr(v)})"
    if row.get("success") not in ("true", "false") or row.get("collided", "") not in ("true", "false", ""):
        return "bad success / collided flag"
    return ""


def _write_table(path: Path, columns, rows) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in rows:
            w.writerow([r.get(c, "") for c in columns])
    os.replace(tmp, path)


def _float(s):
    try:
        return float(s) if s != "" else float("nan")
    except (TypeError, ValueError):
        return float("nan")


def compare_tables(a, b, ignore=WALL_COLUMNS) -> list:
    """Differences [(row index, column, a value, b value)] between two campaign tables (row dicts)."""
    diffs = []
    if len(a) != len(b):
        return [(-1, "rows", len(a), len(b))]
    for k, (ra, rb) in enumerate(zip(a, b)):
        for col in ra:
            if col not in ignore and ra.get(col) != rb.get(col):
                diffs.append((k, col, ra.get(col), rb.get(col)))
    return diffs
