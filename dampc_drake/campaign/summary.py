"""Campaign summary: per-controller statistics of the table, summary.md."""
from __future__ import annotations

from typing import TYPE_CHECKING

import json

import numpy as np

from .table import _float

if TYPE_CHECKING:
    from .spec import CampaignSpec


def summarize_by_noise(spec: "CampaignSpec", rows) -> dict | None:
    """``noise_levels`` campaigns: {level: {controller: statistics of ``summarize``}}; else None."""
    if not getattr(spec, "noise_levels", None):
        return None
    return {f"{lv:g}": summarize(spec, [r for r in rows if r.get("noise_scale", "") != ""
                                        and float(r["noise_scale"]) == lv])
            for lv in sorted(set(spec.noise_levels))}


def summarize(spec: "CampaignSpec", rows) -> dict:
    """Per controller: counts, success rate, RMSE and clearance statistics (from table rows)."""
    out = {}
    for c in spec.controllers:
        rs = [r for r in rows if r["controller"] == c]
        ok = [r for r in rs if r["status"] == "ok"]
        rmse = np.array([_float(r["position_rmse_m"]) for r in ok])
        clear = np.array([_float(r["min_obstacle_clearance_m"]) for r in ok])
        clear = clear[np.isfinite(clear)]
        wall = np.array([_float(r["wall_time_s"]) for r in ok])

        def stat(a, fn):
            a = a[np.isfinite(a)]
            return float(fn(a)) if a.size else None

        out[c] = {
            "tasks": len(rs), "ok": len(ok), "solver_failed": sum(r["status"] == "solver_failed" for r in rs),
            "failed": sum(r["status"] == "failed" for r in rs),
            "collided": sum(r["collided"] == "true" for r in rs),
            "success": sum(r["success"] == "true" for r in rs),
            "success_rate": (sum(r["success"] == "true" for r in rs) / len(rs)) if rs else None,
            "rmse_median_m": stat(rmse, np.median), "rmse_p90_m": stat(rmse, lambda a: np.percentile(a, 90)),
            "rmse_max_m": stat(rmse, np.max), "clearance_min_m": stat(clear, np.min),
            "clearance_median_m": stat(clear, np.median), "wall_time_median_s": stat(wall, np.median),
        }
    return out


def summary_markdown(spec: "CampaignSpec", summary: dict, wall_s: float | None, by_noise: dict | None = None) -> str:
    b = spec.base
    lines = [f"# campaign {spec.name}", "",
             f"- base scenario {b.name}{' (fast)' if b.is_fast else ''}, {b.duration:g} s, MPC {b.mpc_rate_hz:g} Hz, "
             f"plant {b.plant}; {spec.n_samples} samples, seed {spec.seed}",
             f"- success = status ok, no collision, position RMSE <= {spec.success_rmse_m:g} m",
             f"- mismatch ranges: {json.dumps(spec.raw['mismatch'])}",
             f"- disturbance ranges: {json.dumps(spec.disturbance)}"]
    if wall_s is not None:
        lines.append(f"- wall time of this invocation: {wall_s:.1f} s")
    lines += ["", "| controller | tasks | ok | failed | solver_failed | collided | success rate | RMSE median [m] "
              "| RMSE p90 [m] | min clearance [m] |", "|---|" + "---|" * 9]

    def f(v, spec_=".4f"):
        return "–" if v is None else format(v, spec_)

    for c, s in summary.items():
        lines.append(f"| {c} | {s['tasks']} | {s['ok']} | {s['failed']} | {s['solver_failed']} | {s['collided']} | "
                     f"{f(s['success_rate'], '.1%')} | {f(s['rmse_median_m'])} | {f(s['rmse_p90_m'])} | "
                     f"{f(s['clearance_min_m'])} |")
    if by_noise:
        lines += ["", "| noise level | controller | samples | RMSE median [m] | RMSE p90 [m] | success rate |",
                  "|---|---|---|---|---|---|"]
        for lv, per in by_noise.items():
            for c, s in per.items():
                lines.append(f"| {lv} | {c} | {s['ok']} | {f(s['rmse_median_m'])} | {f(s['rmse_p90_m'])} | "
                             f"{f(s['success_rate'], '.1%')} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# Campaign
# ----------------------------------------------------------------------------------------------
