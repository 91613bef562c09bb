"""Where does DA-MPC's obstacle-avoidance advantage come from? (scenarios 3 and 4)

Runs, on the paper's settings (MuJoCo 1 kHz, NDOB 1 kHz, MPC 200 Hz):

* ``vanilla-mpc``: Problem 1, obstacles not tightened (the paper's baseline);
* ``vanilla-mpc + margin``: Problem 1 with the DA-MPC's eq. 45 margin on every obstacle
  (a baseline the paper does not have: it separates the effect of the tightening from the
  effect of the disturbance model);
* ``da-mpc``: Problem 2 with the eq. 45 margin.

and prints min clearance, collision, RMSE and mean thrust. Usage:
python benchmarks/ablation_tightening.py [--json PATH] [--fast]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dampc_drake.builtin_scenarios import SCENARIO3, SCENARIO4
from dampc_drake.closed_loop import eq45_bound, simulate
from dampc_drake.metrics import compute_metrics, normalize_log


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--fast", action="store_true", help="shortened scenarios (smoke run)")
    args = ap.parse_args(argv)
    report = {}
    print(f"{'scenario':10s} {'controller':22s} {'margin m':>9s} {'min clear m':>12s} {'collided':>9s} "
          f"{'RMSE m':>8s} {'thrust N':>9s}")
    for sc in (SCENARIO3, SCENARIO4):
        if args.fast:
            sc = sc.fast()
        margin = eq45_bound(sc, sc.vehicle)
        rows = {}
        for name, ctrl, tight in (("vanilla-mpc", "vanilla-mpc", None),
                                  ("vanilla-mpc + margin", "vanilla-mpc", margin),
                                  ("da-mpc", "da-mpc", None)):
            log = normalize_log(simulate(sc, ctrl, tightening=tight))
            m = compute_metrics(sc, log)
            rows[name] = {"margin_m": float(log["tightening_m"]), "min_obstacle_clearance_m": m["min_obstacle_clearance_m"],
                          "collided": m["collided"], "position_rmse_m": m["position_rmse_m"]["norm"],
                          "mean_total_thrust_N": m["mean_total_thrust_N"]}
            r = rows[name]
            print(f"{sc.name:10s} {name:22s} {r['margin_m']:9.4f} {r['min_obstacle_clearance_m']:12.4f} "
                  f"{str(r['collided']):>9s} {r['position_rmse_m']:8.4f} {r['mean_total_thrust_N']:9.3f}")
        report[sc.name] = rows
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
