"""``dampc`` command line: list and run the paper's scenarios.

    dampc list
    dampc run scenario1|scenario2|scenario3|scenario4|all|path/to/file.yaml
              [--controllers vanilla-mpc,da-mpc] [--out DIR] [--fast] [--jobs N]
              [--plant mujoco|drake] [--realistic] [--point-vehicle] [--held-frame body|world] [--quiet]
              [--no-replay] [--meshcat]
    dampc campaign spec.yaml [--out DIR] [--workers N] [--scheduler ADDRESS] [--serial]
              [--max-tasks N] [--quiet]

Exit codes: 0 success; 2 bad input (unknown scenario or controller, unwritable or empty output
directory, malformed scenario or spec file, a repeated option) with one stderr line of at most
``MAX_MESSAGE`` characters and nothing written; 1 a run failed: a simulation raised (Drake,
MuJoCo, the solver; ``SystemExit`` included) or more than ``metrics.SOLVER_FAILED_FRACTION_LIMIT``
of a controller's MPC solves failed. The result folder is then still written, with the cause
under ``failed`` in ``metrics.json``, and stderr gets one line per failed scenario. 130 / 143:
interrupted by SIGINT / SIGTERM (handled alike; temporary folders and worker processes removed).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from dampc_drake import __version__

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
MAX_MESSAGE = 280  # characters of the one stderr line (a message never floods the terminal)


class _UsageError(Exception):
    pass


class _RunFailed(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (raised, so main() owns the exit code)."""

    def error(self, message):
        raise _UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    from dampc_drake.controllers import NAMES as CONTROLLERS
    from dampc_drake.scenario import PLANTS

    p = _Parser(
        prog="dampc",
        description="Disturbance-aware MPC (Kim and Kim, IROS 2024) on Drake: run the paper's scenarios.",
    )
    p.add_argument("--version", action="version", version=f"dampc {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{list,run,campaign}", parser_class=_Parser)
    sub.add_parser("list", help="list the built-in scenarios")
    r = sub.add_parser("run", help="simulate scenarios and write logs, metrics and figures")
    r.add_argument("target", help="scenario1..scenario4, 'all', or a scenario .yaml/.json file")
    r.add_argument(
        "--controllers",
        nargs="+",
        action="append",
        metavar="NAME",
        help=f"controllers to run (space or comma separated; default: the scenario's): {', '.join(CONTROLLERS)}",
    )
    r.add_argument("--out", default="results", help="output directory (default: results)")
    r.add_argument("--fast", action="store_true", help="short runs at a lower MPC rate (for tests)")
    r.add_argument("--jobs", type=int, default=2, help="parallel controller runs (default: 2)")
    r.add_argument("--plant", choices=PLANTS, default=None, help="reference plant (default: the scenario's, mujoco)")
    r.add_argument("--realistic", action="store_true",
                   help="realistic loop: sensors, state estimator, rotor lag, latency (dampc_drake/realism.py); "
                        "a scenario's own realism block is kept")
    r.add_argument("--point-vehicle", action="store_true",
                   help="the paper's geometry: a point vehicle (vehicle_radius 0) with obstacle constraints at "
                        "the MPC knots only (intersample false)")
    r.add_argument("--held-frame", choices=("body", "world"), default=None,
                   help="frame in which DA-MPC holds its estimate over the horizon (default: the scenario's, "
                        "body = eq. 37b)")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.add_argument("--no-replay", action="store_true", help="skip the Meshcat HTML replays")
    r.add_argument("--meshcat", action="store_true",
                   help="live Meshcat view of the Diagram while it runs (URL printed; the controllers then run one "
                        "after the other) and each recording as meshcat_<controller>.html")
    c = sub.add_parser("campaign", help="Monte Carlo campaign of a scenario family on Dask (see dampc_drake/campaign/)")
    c.add_argument("spec", help="campaign spec .yaml/.json")
    c.add_argument("--out", default=None, help="output directory (default: campaigns/<spec stem>); re-running resumes")
    c.add_argument("--workers", type=int, default=None, help="LocalCluster process workers (default: one per core)")
    c.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use this running Dask scheduler instead")
    c.add_argument("--serial", action="store_true", help="no Dask: run the tasks one after the other in this process")
    c.add_argument("--max-tasks", type=int, default=None, help="stop after this many new tasks (resume later)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def resolve_targets(target: str) -> list:
    """Scenario objects for a name, 'all', or a file path (ValueError on bad input)."""
    from dampc_drake import builtin_scenarios
    from dampc_drake.scenario import load_scenario_file

    if target == "all":
        return list(builtin_scenarios.BUILTIN.values())
    if target in builtin_scenarios.BUILTIN:
        return [builtin_scenarios.get(target)]
    path = Path(target)
    if path.suffix.lower() in (".yaml", ".yml", ".json") or path.exists():
        if not path.is_file():
            what = "is not a regular file" if path.exists() else "does not exist"
            raise ValueError(f"scenario file {target!r} {what}")
        return [load_scenario_file(path)]
    return [builtin_scenarios.get(target)]  # raises with the list of known names


def _cmd_list() -> int:
    from dampc_drake import builtin_scenarios

    for s in builtin_scenarios.BUILTIN.values():
        obs = f", {len(s.obstacles)} obstacles" if s.obstacles else ""
        print(f"{s.name:<10s} {s.duration:5.1f} s, MPC {s.mpc_rate_hz:g} Hz{obs}; controllers {', '.join(s.controllers)}")
        print(f"{'':<10s} {s.description}")
    return EXIT_OK


def _cmd_run(args) -> int:
    from dampc_drake import runner

    if not args.out.strip():
        raise ValueError("--out must name a directory, got an empty string")
    controllers = None
    if args.controllers:
        if len(args.controllers) > 1:
            raise ValueError("--controllers given more than once; list every controller after one --controllers")
        controllers = [c for item in args.controllers[0] for c in item.split(",") if c]
    scenarios = resolve_targets(args.target)
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    if args.plant is not None:
        scenarios = [s.replace(plant=args.plant) for s in scenarios]
    if args.realistic:
        from dampc_drake.realism import REALISTIC

        scenarios = [s if s.realism is not None else s.replace(realism=REALISTIC) for s in scenarios]
    if args.held_frame is not None:
        scenarios = [s.replace(held_estimate_frame=args.held_frame) for s in scenarios]
    if args.point_vehicle:
        scenarios = [s.replace(vehicle_radius=0.0, intersample=False) for s in scenarios]
    checked = [(s, runner.check_controllers(s, controllers)) for s in scenarios]
    out = runner.prepare_out_dir(args.out)
    simulate_fn = runner.default_simulate_fn()
    t0 = time.perf_counter()
    failed = 0
    for s, ctrls in checked:
        ts = time.perf_counter()
        try:
            res = runner.run_scenario(
                s, ctrls, out, fast=args.fast, simulate_fn=simulate_fn, jobs=args.jobs, progress=not args.quiet,
                replay=not args.no_replay, meshcat=args.meshcat,
            )
        except KeyboardInterrupt:
            raise
        except (Exception, SystemExit) as exc:  # input was checked above: this is a failed run, not bad input
            raise _RunFailed(f"{s.name}: {runner.one_line(exc)}") from exc
        nfig = sum(1 for f in res.files if f.suffix == ".png")
        print(f"{s.name}: wrote {res.out_dir}/ (metrics.json, summary.md, {nfig} figures) in {time.perf_counter() - ts:.1f} s")
        if res.failures:
            failed += 1
            causes = "; ".join(f"{c}: {cause}" for c, cause in res.failures.items())
            print(_clip(f"dampc: run failed: {s.name}: {causes}"), file=sys.stderr)
    if len(checked) > 1:
        print(f"total wall time {time.perf_counter() - t0:.1f} s")
    return EXIT_FAILED if failed else EXIT_OK


def _cmd_campaign(args) -> int:
    from dampc_drake import campaign

    if args.out is not None and not args.out.strip():
        raise ValueError("--out must name a directory, got an empty string")
    spec = campaign.load_spec(args.spec)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.max_tasks is not None and args.max_tasks < 0:
        raise ValueError(f"--max-tasks must be >= 0, got {args.max_tasks}")
    if args.serial and args.scheduler:
        raise ValueError("--serial and --scheduler exclude each other")
    out = Path(args.out) if args.out else Path("campaigns") / Path(args.spec).stem
    try:
        res = campaign.run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler, serial=args.serial,
                                    progress=not args.quiet, max_tasks=args.max_tasks)
    except (ValueError, KeyboardInterrupt):
        raise
    except (Exception, SystemExit) as exc:
        raise _RunFailed(f"campaign {spec.name}: {type(exc).__name__}: {_one_line(exc)}") from exc
    print(f"campaign {spec.name}: {res.executed} tasks run, {res.skipped} already done, wrote {res.table} "
          f"in {res.wall_s:.1f} s")
    for c, s in res.summary.items():
        rate = "–" if s["success_rate"] is None else f"{s['success_rate']:.1%}"
        med = "–" if s["rmse_median_m"] is None else f"{s['rmse_median_m']:.4f} m"
        print(f"  {c:<11s} success {rate:>6s}  RMSE median {med}  failed {s['failed']}/{s['tasks']}")
    return EXIT_OK


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _clip(line: str) -> str:
    return line if len(line) <= MAX_MESSAGE else line[:MAX_MESSAGE - 3] + "..."


def main(argv=None) -> int:
    from dampc_drake.lifecycle import handle_sigterm, restore_sigterm

    previous = handle_sigterm()
    try:
        return _main(argv)
    finally:
        restore_sigterm(previous)


def _main(argv) -> int:
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help / --version
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        if args.command is None:
            parser.print_help()
            return EXIT_USAGE
        if args.command == "list":
            return _cmd_list()
        if args.command == "campaign":
            return _cmd_campaign(args)
        return _cmd_run(args)
    except _RunFailed as exc:
        print(_clip(f"dampc: run failed: {_one_line(exc)}"), file=sys.stderr)
        return EXIT_FAILED
    except (_UsageError, ValueError) as exc:
        print(_clip(f"dampc: error: {_one_line(exc)}"), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        print("dampc: interrupted", file=sys.stderr)
        return 143 if "signal" in str(exc) else 130
    except ImportError as exc:
        print(_clip(f"dampc: simulation unavailable: {_one_line(exc)}"), file=sys.stderr)
        return EXIT_FAILED
    except (Exception, SystemExit) as exc:  # simulation failures: one line, no traceback
        print(_clip(f"dampc: failed: {type(exc).__name__}: {_one_line(exc)}"), file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
