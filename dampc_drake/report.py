"""The README's result tables, generated from committed result files, never typed.

    python -m dampc_drake.report README.md           # rewrite the generated blocks in place
    python -m dampc_drake.report --check README.md   # exit 1 if the README disagrees with the files

Sources (all committed): ``docs/results/<setting>/<scenario>/metrics.json``, copies of the
``metrics.json`` files of full ``dampc run all`` runs in each setting of ``SETTINGS``, and the
benchmark results ``benchmarks/results/*.json`` (``benchmarks_table``; each file records the
commit, machine and load average of its run, ``benchmarks/_meta.py``). A block in
the README is the text between ``<!-- generated: NAME -->`` and ``<!-- /generated: NAME -->``;
``tests/test_report.py`` fails when a block differs from what this module makes of the files.

The paper's claims C1-C8 (Sec. V) and the rule that decides whether each holds are written
once, in ``CLAIMS`` below.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "results"

#: (key, folder under docs/results, column title, how it was run)
SETTINGS = (
    ("ideal", "ideal", "ideal loop, airframe", "`dampc run all` (vehicle radius 0.353 m, constraints between knots)"),
    ("point", "point", "ideal loop, point vehicle (paper)",
     "`dampc run all --point-vehicle` (vehicle radius 0, constraints at the knots only)"),
    ("realistic", "realistic", "realistic loop, airframe", "`dampc run all --realistic`"),
)
SCENARIOS = ("scenario1", "scenario2", "scenario3", "scenario4")
SHORT = {"da-mpc": "DA", "l1-nmpc": "L1", "vanilla-mpc": "vanilla"}


def load(setting_dir: str, root: Path = RESULTS) -> dict:
    """{scenario: metrics.json contents} of one setting (missing scenarios are left out)."""
    out = {}
    for s in SCENARIOS:
        f = root / setting_dir / s / "metrics.json"
        if f.is_file():
            out[s] = json.loads(f.read_text())
    return out


def _c(r, s, ctrl):
    return r[s]["controllers"].get(ctrl) if s in r else None


def _mm(v) -> str:
    return "-" if v is None else f"{1e3 * v:.1f} mm"


def _ss(r, s, ctrl, k):
    m = _c(r, s, ctrl)
    return None if m is None else m["steady_state_error_m"][k]["norm"]


def _claim_ss(k, rule):
    def f(r):
        v = {c: _ss(r, "scenario1", c, k) for c in ("da-mpc", "l1-nmpc", "vanilla-mpc")}
        if any(x is None for x in v.values()):
            return "not run", None
        text = ", ".join(f"{SHORT[c]} {_mm(x)}" for c, x in v.items())
        return text, rule(v)
    return f


def _c3(r):
    v = {c: (_c(r, "scenario1", c) or {}).get("mean_total_thrust_N") for c in ("da-mpc", "l1-nmpc", "vanilla-mpc")}
    if any(x is None for x in v.values()):
        return "not run", None
    return ", ".join(f"{SHORT[c]} {x:.3f} N" for c, x in v.items()), v["da-mpc"] < min(v["l1-nmpc"], v["vanilla-mpc"])


def _c4(r):
    m = {c: _c(r, "scenario2", c) for c in ("da-mpc", "l1-nmpc", "vanilla-mpc")}
    if any(x is None for x in m.values()):
        return "not run", None
    txt = "; ".join(f"{SHORT[c]} " + " / ".join(f"{1e3 * x['position_rmse_m'][a]:.1f}" for a in "xyz") + " mm"
                    for c, x in m.items())
    best = [all(m["da-mpc"]["position_rmse_m"][a] < m[c]["position_rmse_m"][a] for c in ("l1-nmpc", "vanilla-mpc"))
            for a in "xyz"]
    return txt + ("" if all(best) else f" (DA best in {''.join(a for a, b in zip('xyz', best) if b) or 'none'})"), all(best)


def _c5(r):
    m = _c(r, "scenario2", "da-mpc")
    if m is None or m.get("estimate_rmse_N") is None:
        return "not run", None
    off = r["scenario2"]["scenario"]["disturbance"].get("offset", [0, 0, 0])[:3]
    ref = sum(v * v for v in off) ** 0.5
    return f"force RMSE {m['estimate_rmse_N']:.3f} N ({100 * m['estimate_rmse_N'] / ref:.1f} % of the mean force)", \
        m["estimate_rmse_N"] <= 0.1 * ref


def _collide(scen):
    def f(r):
        v, d = _c(r, scen, "vanilla-mpc"), _c(r, scen, "da-mpc")
        if v is None or d is None:
            return "not run", None
        txt = (f"vanilla {_mm(v['min_obstacle_clearance_m'])} ({'collided' if v['collided'] else 'clear'}), "
               f"DA {_mm(d['min_obstacle_clearance_m'])} ({'collided' if d['collided'] else 'clear'}); "
               f"RMSE vanilla {_mm(v['position_rmse_m']['norm'])}, DA {_mm(d['position_rmse_m']['norm'])}")
        passes = not d["collided"] and d["position_rmse_m"]["norm"] <= PASS_RMSE_M
        return txt, bool(v["collided"] and passes)
    return f


#: DA-MPC "passes" an obstacle scenario when it does not collide and follows the line through
#: it (position RMSE <= this [m]); a vehicle that flees the obstacles is clear but does not pass.
PASS_RMSE_M = 0.5


def _c7(r):
    d = _c(r, "scenario3", "da-mpc")
    if d is None or d.get("bound_max_ratio") is None:
        return "not run", None
    return f"max ‖x_r - x_p‖ / bound = {d['bound_max_ratio']:.3f}", d["bound_max_ratio"] <= 1.0


#: (id, the paper's claim, function(results) -> (numbers, holds))
CLAIMS = (
    ("C1", "S1, 3 N along -z (matched): DA-MPC and L1-NMPC remove the offset, vanilla does not "
           "(steady-state error)",
     _claim_ss(0, lambda v: max(v["da-mpc"], v["l1-nmpc"]) < 0.2 * v["vanilla-mpc"])),
    ("C2", "S1, 3 N along +x (unmatched): only DA-MPC removes it",
     _claim_ss(1, lambda v: v["da-mpc"] < 0.2 * min(v["l1-nmpc"], v["vanilla-mpc"]))),
    ("C3", "S1: DA-MPC uses the least thrust (mean total thrust)", _c3),
    ("C4", "S2: DA-MPC tracks best in x, y and z (RMSE x / y / z)", _c4),
    ("C5", "S2 (Fig. 9b): the NDOB estimates the disturbance (error <= 10 % of the mean force)", _c5),
    ("C6", "S3: vanilla MPC hits an obstacle, DA-MPC passes (min clearance; passing: no collision "
           "and RMSE <= 0.5 m)", _collide("scenario3")),
    ("C7", "S3 (Fig. 10c): measured error below the eq. 45 bound", _c7),
    ("C8", "S4: vanilla collides in the clutter, DA-MPC passes (as C6)", _collide("scenario4")),
)


def _yes(h) -> str:
    return "not run" if h is None else ("**yes**" if h else "**no**")


def claims_table(results: dict) -> str:
    """Markdown: one row per claim, one column per setting (numbers, then whether it holds)."""
    keys = [k for k, *_ in SETTINGS]
    head = "| claim | " + " | ".join(title for _, _, title, _ in SETTINGS) + " |"
    lines = [head, "|---|" + "---|" * len(keys)]
    for cid, text, fn in CLAIMS:
        cells = []
        for k in keys:
            nums, holds = fn(results[k]) if results[k] else ("not run", None)
            cells.append(f"{_yes(holds)}: {nums}" if holds is not None else nums)
        lines.append(f"| {cid} {text} | " + " | ".join(cells) + " |")
    lines.append("")
    lines += [f"- {title}: {how}; files `docs/results/{folder}/`" for _, folder, title, how in SETTINGS]
    return "\n".join(lines)


def safety_table(results: dict) -> str:
    """Markdown: scenarios 3-4, per setting and controller, the safety and recovery metrics."""
    lines = ["| setting | scenario | controller | vehicle radius | min clearance | collided | time inside own margin "
             "| RMSE | fallback fraction | cold restarts | failed solves |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, _, title, _ in SETTINGS:
        r = results[key]
        for s in ("scenario3", "scenario4"):
            for c in ("vanilla-mpc", "da-mpc"):
                m = _c(r, s, c)
                if m is None:
                    continue
                lines.append(
                    f"| {title} | {s} | {c} | {m.get('vehicle_radius_m', 0.0):.3f} m | {_mm(m['min_obstacle_clearance_m'])} "
                    f"| {'yes' if m['collided'] else 'no'} | {m.get('time_inside_margin_s', 0.0):.2f} s "
                    f"| {_mm(m['position_rmse_m']['norm'])} | {m.get('fallback_fraction', 0.0):.3f} "
                    f"| {m.get('cold_restarts', 0)} | {m.get('solver_failed_count', 0)} |")
    return "\n".join(lines)


def frame_table(body: dict, world: dict) -> str:
    """DA-MPC with the estimate held in the body frame (eq. 37b, the default) against the world
    frame, per scenario (ideal loop, airframe): RMSE, steady-state errors, min clearance."""
    lines = ["| scenario | held frame | position RMSE | steady-state error(s) | min clearance |", "|---|---|---|---|---|"]
    for s in SCENARIOS:
        for name, r in (("body (eq. 37b)", body), ("world", world)):
            m = _c(r, s, "da-mpc")
            if m is None:
                lines.append(f"| {s} | {name} | not run | | |")
                continue
            ss = ", ".join(_mm(x["norm"]) for x in m["steady_state_error_m"])
            lines.append(f"| {s} | {name} | {_mm(m['position_rmse_m']['norm'])} | {ss} "
                         f"| {_mm(m['min_obstacle_clearance_m'])} |")
    return "\n".join(lines)


def _summary(folder: str) -> dict | None:
    """A committed campaign summary (``docs/<folder>/summary.json``), or None."""
    f = ROOT / "docs" / folder / "summary.json"
    return json.loads(f.read_text()) if f.is_file() else None


def campaign_table(folder: str) -> str:
    """Markdown from a committed campaign summary (``docs/<folder>/summary.json``)."""
    s = _summary(folder)
    if s is None:
        return f"(no committed campaign in docs/{folder}/)"
    lines = ["| controller | samples | collided | min clearance (min / median) | success | RMSE median |",
             "|---|---|---|---|---|---|"]
    for c, v in s["controllers"].items():
        lines.append(f"| {c} | {v.get('tasks')} | {v.get('collided')} | {_mm(v.get('clearance_min_m'))} / "
                     f"{_mm(v.get('clearance_median_m'))} | {100 * (v.get('success_rate') or 0):.0f} % "
                     f"| {_mm(v.get('rmse_median_m'))} |")
    return "\n".join(lines)


def noise_table(folder: str) -> str:
    """Markdown from a committed ``noise_levels`` campaign summary: RMSE per level and controller."""
    s = _summary(folder)
    if s is None:
        return f"(no committed campaign in docs/{folder}/)"
    by = s.get("by_noise_level") or {}
    ctrls = list(s["controllers"])
    lines = ["| sensor noise (x preset) | " + " | ".join(f"{c} RMSE median (p90)" for c in ctrls) + " |",
             "|---|" + "---|" * len(ctrls)]
    for lv, per in by.items():
        cells = [f"{_mm(per[c].get('rmse_median_m'))} ({_mm(per[c].get('rmse_p90_m'))}), n = {per[c].get('ok')}"
                 for c in ctrls]
        lines.append(f"| {lv} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


BENCH = ROOT / "benchmarks" / "results"


def _bench(name: str, root: Path = BENCH):
    f = root / f"{name}.json"
    return json.loads(f.read_text()) if f.is_file() else None


def _run_line(name: str, data: dict | None) -> str:
    """Where a benchmark file comes from: commit, CPUs and the load average at both ends."""
    meta = (data or {}).get("_meta") or {}
    if "commit" not in meta:
        return f"`{name}.json`: commit and load not recorded (run before benchmarks/_meta.py)"
    m = meta.get("machine", {})
    load = lambda k: "/".join(f"{v:.1f}" for v in meta.get(k, [])) or "?"
    return (f"`{name}.json`: commit `{meta['commit'][:12]}`, {meta.get('date_utc', '?')}, "
            f"{m.get('cpu_count', '?')} CPUs, load average (1/5/15 min) {load('loadavg_start')} at the start, "
            f"{load('loadavg_end')} at the end")


def _ms(r, key="median") -> str:
    return "-" if r is None or "time_ms" not in r else f"{r['time_ms'][key]:.2f}"


def benchmarks_table(root: Path = BENCH) -> str:
    """Markdown from ``benchmarks/results/{solver,closed_loop,campaign,first_run,ndob,scaling,tolerance}.json``:
    solver instances with the peers run in the same process (and ours / peer time ratios), the
    closed loop's wall time per simulated second with its split, the campaign throughput, the first
    run's compile time, the NDOB per update, scaling, tolerance, and where each file comes from."""
    lines = []
    sol = _bench("solver", root)
    if sol:
        lines += ["| instance | ours, ms median / p95 (iterations) | Crocoddyl BoxFDDP | IPOPT | CSQP "
                  "| ours / Crocoddyl | ours / IPOPT |", "|---|---|---|---|---|---|---|"]
        ratios = sol.get("_comparison", {}).get("ratios", {})
        for inst, row in sol.items():
            if inst.startswith("_"):
                continue
            o = row.get("ours")
            cell = lambda r: "-" if r is None or "time_ms" not in r else f"{_ms(r)} / {_ms(r, 'p95')}"
            ratio = lambda peer: (f"{ratios[f'{inst}/{peer}']['time_median_ratio']:.2f}"
                                  if f"{inst}/{peer}" in ratios else "-")
            its = "" if o is None else f" ({o.get('iterations', float('nan')):.1f})"
            lines.append(f"| {inst} | {cell(o)}{its} | {cell(row.get('crocoddyl'))} | {cell(row.get('ipopt'))} "
                         f"| {cell(row.get('csqp'))} | {ratio('crocoddyl')} | {ratio('ipopt')} |")
        lines.append("")
    cl = _bench("closed_loop", root)
    if cl:
        rates = cl.get("rates_hz", {})
        lines += [f"Closed loop, {cl.get('scenario')} for {cl.get('simulated_s')} simulated s (plant "
                  f"{rates.get('plant', 0):g} Hz, NDOB {rates.get('ndob', 0):g} Hz, MPC {rates.get('mpc', 0):g} Hz), "
                  "wall seconds per simulated second:", "",
                  "| controller | wall / sim | solver | plant | NDOB | L1 | framework | solve ms median / p95 |",
                  "|---|---|---|---|---|---|---|---|"]
        for c, r in cl["controllers"].items():
            sp = r["split_wall_per_sim_s"]
            lines.append(f"| {c} | {r['rtf']:.3f} | {sp['solver']:.3f} | {sp['plant']:.3f} | {sp['observer']:.3f} "
                         f"| {sp['l1']:.3f} | {sp['framework']:.3f} | {r['solve_time_ms']['median']:.2f} / "
                         f"{r['solve_time_ms']['p95']:.2f} |")
        lines.append("")
    cp = _bench("campaign", root)
    if cp:
        lines += [f"Campaign throughput (`benchmarks/campaign.py`, `{cp['spec']}`): {cp['tasks']} runs of "
                  f"{cp['simulated_s_per_run']:g} simulated s on {cp['workers']} Dask workers in {cp['wall_s']:.1f} s, "
                  f"**{cp['runs_per_hour']:.0f} runs per hour** ({cp['overhead_s']:.1f} s of it not simulation: "
                  "start-up, scheduling, metrics, the table).", "",
                  "| controller | run wall s, median | wall / sim, median | failed |", "|---|---|---|---|"]
        lines += [f"| {c} | {r['run_wall_s_median']:.2f} | {r['wall_per_sim_median']:.3f} | {r['failed']} |"
                  for c, r in cp["controllers"].items()]
        lines.append("")
    fr = _bench("first_run", root)
    if fr:
        cold, warm = fr["runs"][0]["cold"], fr["runs"][0]["warm"]
        lines += [f"First run (`benchmarks/first_run.py`): `{fr['command']}` with an empty numba cache "
                  f"**{fr['cold_wall_s_median']:.1f} s** wall ({cold['cpu_s']:.1f} s CPU over all processes), "
                  f"with the cache it left {fr['warm_wall_s_median']:.1f} s ({warm['cpu_s']:.1f} s CPU).", ""]
    nd = _bench("ndob", root)
    if nd:
        lines += ["| NDOB | us per update, median (min) |", "|---|---|"]
        lines += [f"| {r['case']} | {r['median_us']:.1f} ({r['min_us']:.1f}) |" for r in nd["results"]]
        lines.append("")
    sc = _bench("scaling", root)
    if sc:
        lines += ["Scaling of the warm MPC step (B4 as a receding horizon; `benchmarks/scaling.py`, figure "
                  "`docs/figures/scaling.png`):", "",
                  "| N | obstacles | rows per stage | step ms median / p95 | iterations | ms per iteration |",
                  "|---|---|---|---|---|---|"]
        for key in ("horizon", "obstacles"):
            for r in sc[key]["rows"]:
                lines.append(f"| {r['N']} | {r['obstacles']} | {r['nc']} | {r['step_ms']['median']:.3f} / "
                             f"{r['step_ms']['p95']:.3f} | {r['iterations_median']:.1f} | {r['ms_per_iteration']:.3f} |")
        lines.append("")
        for key, x in (("horizon", "N"), ("obstacles", "obstacle")):
            f = sc[key]["fit_iteration"]
            lines.append(f"- time per iteration against {key}: {f['intercept_ms']:.3f} + {f['slope_ms_per_unit']:.4f} "
                         f"ms per {x}, R^2 {f['r2']:.3f}, log-log slope {f['loglog_slope']:.2f}")
        lines.append("")
    tl = _bench("tolerance", root)
    if tl:
        lines += [f"Solver tolerance in the closed loop (`benchmarks/tolerance.py`, "
                  f"{'`--fast` scenarios' if tl.get('fast') else 'full scenarios'}):", "",
                  "| scenario | controller | tol | RMSE | min clearance | solve ms median | 0-iteration solves "
                  "| iterations median | at the cap | failed |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in tl["rows"]:
            st = r["solve_time_ms"] or {}
            z = st.get("zero_iteration_fraction")
            lines.append(f"| {r['scenario']} | {r['controller']} | {r['tol']:.0e} | {_mm(r['position_rmse_m'])} "
                         f"| {_mm(r['min_obstacle_clearance_m'])} | {st.get('median', float('nan')):.2f} "
                         f"| {'-' if z is None else f'{100 * z:.1f} %'} | {st.get('iterations_median', float('nan')):.1f} "
                         f"| {r['iteration_cap']} | {r['failed']} |")
        lines.append("")
    lines += [f"- {_run_line(n, d)}" for n, d in (("solver", sol), ("closed_loop", cl), ("campaign", cp),
                                                  ("first_run", fr), ("ndob", nd), ("scaling", sc),
                                                  ("tolerance", tl)) if d]
    return "\n".join(lines)


def blocks() -> dict:
    results = {k: load(folder) for k, folder, *_ in SETTINGS}
    return {"claims": claims_table(results), "safety": safety_table(results),
            "held_frame": frame_table(results["ideal"], load("world")),
            "campaign_obstacle_field": campaign_table("campaign_obstacle_field"),
            "campaign_noise": noise_table("campaign_noise_scenario2"),
            "benchmarks": benchmarks_table()}


_BLOCK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /generated: (?P=name) -->)", re.S)


def render(text: str, made: dict) -> str:
    def sub(m):
        name = m.group("name")
        return m.group(1) + made[name].rstrip("\n") + "\n" + m.group(4) if name in made else m.group(0)
    return _BLOCK.sub(sub, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Generate the README's result tables from committed result files.")
    ap.add_argument("readme", nargs="?", default=str(ROOT / "README.md"))
    ap.add_argument("--check", action="store_true", help="exit 1 if the README disagrees with the files")
    args = ap.parse_args(argv)
    path = Path(args.readme)
    text = path.read_text()
    new = render(text, blocks())
    if args.check:
        if new != text:
            print(f"{path}: generated tables are out of date (python -m dampc_drake.report {path})", file=sys.stderr)
            return 1
        return 0
    path.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
