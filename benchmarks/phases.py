#!/usr/bin/env python
"""Where the time of a warm IP-DDP MPC step goes: B4 and B4-obs, per phase.

The instances are those of ``benchmarks/solver.py`` (built here, not imported): hover at
(1, 0, 1) to the set point (0, 0, 0.5), N = 20 knots of 50 ms, the benchmark cost
(``core.solver.ocp.BENCHMARK_WEIGHTS``); B4-obs adds the sphere c = (0.5, 0, 0.75), r = 0.2 at the
knots. One cold solve (tol 1e-7, untimed), then ``--steps`` MPC steps at 100 Hz on the nominal
model (first input held 10 ms, 10 RK4 substeps), each step = ``shifted_warm_start`` (0.2 knot,
barrier floor 1e-4) + building the ``QuadrotorOcp`` + ``IpddpSolver.solve`` (tol 1e-4, at most 30
iterations) + handing the problem's kernels back, as ``benchmarks/solver.py`` times B4.

``--build factory`` (default): the problem is built as the MPC builds it at every tick
(``core.solver.ocp.QuadrotorOcpFactory.build``, its kernels and scratch reused across steps,
``QuadrotorOcp.release(recycle=True)`` after the solve; ``core.control.mpc.MpcController.step``),
as Crocoddyl's step in ``benchmarks/solver.py`` reuses its shooting problem. ``--build direct``: a
new ``QuadrotorOcp(...)`` per step, validated in full and with its own compiled evaluation (the
definition of the B4 step up to round four of issue 15, kept for comparison with older files).
``--compare-build``: the working tree's code with both builds, interleaved in the same process
(labels "direct build" and "factory build"; the ratio keys ``*_current_over_baseline`` are factory
over direct); the plans must be equal. A start inside an obstacle's margin gets, in both builds,
the relaxation ``QuadrotorOcp(recover=True)`` computes from that start alone (the closed-loop MPC
instead anchors its relaxation profile over an episode, ``core.control.mpc.recovery_profile``).

Two passes per instance and code version, interleaved in ``--rounds`` rounds:

* clean: the step as above, timed as a whole (median, p95, iterations);
* instrumented: the same step with the model wrapped in a proxy that times every
  ``core.solver.ocp_model.OcpModel`` call and the solver's named steps timed (``_initial_iterate``,
  ``_backward``, ``_line_search``, ``_result``). Phases, in microseconds per step:
  ``shift`` (warm start), ``build`` (``QuadrotorOcp``), ``initial`` (guess rollout, cost,
  constraints), ``linearise`` (``derivatives``), ``kkt`` (``_kkt_error``, the optimality error E7, in codes
that have it), ``backward`` (backward pass incl. its buffers),
  ``forward`` (closed-loop rollouts of the line search), ``ls_cost`` (the line search's cost
  evaluations), ``ls_other`` (the rest of the line search: fraction-to-boundary, merit, filter),
  ``result`` (``OcpResult``: constraints and cost at exit), ``overhead`` (the rest of ``solve``:
  convergence tests, barrier update, bookkeeping). ``convergence_check`` is the part of
  ``linearise`` + ``kkt`` + ``backward`` spent in the final pass of a converged solve, the one that only
  verifies optimality (a split of those two, not an extra phase). The proxy adds about a
  microsecond per call, so the instrumented sum is a little above the clean step.

``--baseline REV``: also run the ``dampc_drake/core`` of git revision REV (extracted to a temporary
directory and imported as a separate package) in the same process, interleaved with the working
tree's, and report the ratios and the largest difference of the plans between the two codes
(the closed loops are the same up to round-off when the numerics are unchanged).

``--clock cpu``: every timing in this thread's CPU time instead of wall time (the same code
paths; on a loaded host the wall-time medians include the waits for a core, the CPU times do not).
A ``time.thread_time`` call costs about 1 us (a system call) against 0.1 us for ``perf_counter``,
so the instrumented sums grow by about 1 us per timed call; the clean step's two reads by 1 us.
Same code on both sides (``--baseline HEAD``, 3 rounds, this host under load) gave median ratios
of 0.93-1.01: differences under about 5 % are not resolved by one run.

Usage: python benchmarks/phases.py [--steps S] [--rounds R] [--baseline REV] [--clock wall|cpu] [--json PATH]
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _meta  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
N, DT, MPC_DT, SUBSTEPS = 20, 0.05, 0.01, 10
X0, P_REF = (1.0, 0.0, 1.0), (0.0, 0.0, 0.5)
SPHERE = ("sphere", (0.5, 0.0, 0.75), 0.2)
MU_FLOOR = 1e-4
# the clock of every timing: wall time (default), or with ``--clock cpu`` this thread's CPU time
# (``time.thread_time``: on a shared host the preemptions by other processes drop out of the A/B)
CLOCK = time.perf_counter
PHASES = ("shift", "build", "initial", "linearise", "kkt", "backward", "forward", "ls_cost", "ls_other", "result",
          "overhead")


class Code:
    """One version of ``dampc_drake.core``: the working tree's, or a git revision's under another
    package name."""

    def __init__(self, pkg: str, label: str, build: str = "factory"):
        self.label = label
        self.build = build  # how its B4 steps build their problems (``instance``)
        self.ipddp = importlib.import_module(f"{pkg}.solver.ipddp")
        self.ocp = importlib.import_module(f"{pkg}.solver.ocp")
        self.params = importlib.import_module(f"{pkg}.model.params")
        self.quad = importlib.import_module(f"{pkg}.model.quadrotor")
        self.warmstart = importlib.import_module(f"{pkg}.solver.warmstart")

    def instance(self, name: str, build: str = "factory"):
        """(make, done): ``make(x)`` the step's problem from the start state x, ``done(ocp)`` called
        after its solve. ``build`` "factory": as the MPC builds it (``core.solver.ocp.
        QuadrotorOcpFactory``, one per receding horizon; the problem's kernels handed back after the
        solve, ``QuadrotorOcp.release(recycle=True)``, ``core.control.mpc.MpcController.step``);
        "direct": a new ``QuadrotorOcp`` per step with its own compiled evaluation (the definition
        of the B4 step up to round four)."""
        obstacles = (self.ocp.ObstacleConstraint(*SPHERE),) if name == "B4-obs" else ()
        p_ref = np.array(P_REF, float)

        def direct(x):
            return self.ocp.QuadrotorOcp(x0=x, p_ref=p_ref, N=N, dt=DT, obstacles=obstacles)

        if build == "direct":
            return direct, None
        proto = direct(self.params.hover_state(X0))
        fac = self.ocp.QuadrotorOcpFactory(N, DT, proto.params, proto.weights, obstacles)
        p_knots = np.empty((N + 1, 3))
        p_knots[:] = p_ref
        clear = self.ocp.no_start_violation
        columns = self.ocp.obstacle_columns(obstacles) if obstacles else None

        def make(x):
            # the usual step (no obstacle violated at the start, the MPC's one compiled test,
            # core.control.mpc.recovery_profile) from the factory; a start inside a margin by the
            # constructor, whose relaxation (recover=True) is that of "direct"
            if obstacles and not clear(x, *columns):
                return direct(x)
            return fac.build(x, p_knots)

        return make, (lambda ocp: ocp.release(True))


def baseline_package(rev: str, tmp: Path) -> str:
    """Extract ``dampc_drake/core`` of ``rev`` into ``tmp/core_<rev>`` and return its package name."""
    name = "core_" + "".join(ch if ch.isalnum() else "_" for ch in rev)
    data = subprocess.run(["git", "archive", rev, "dampc_drake/core"], cwd=ROOT, capture_output=True,
                          check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        tf.extractall(tmp, filter="data")
    (tmp / "dampc_drake" / "core").rename(tmp / name)
    sys.path.insert(0, str(tmp))
    return name


class Timer:
    """Cumulative seconds per phase; ``last_pass``: linearise + backward since the last
    ``derivatives`` call."""

    def __init__(self):
        self.t = {p: 0.0 for p in PHASES}
        self.calls = {"linearise": 0, "backward": 0, "forward": 0}
        self.last_pass = 0.0

    def add(self, phase, dt):
        self.t[phase] += dt
        if phase in self.calls:
            self.calls[phase] += 1


class TimedModel:
    """Proxy of an ``OcpModel`` that times each call into ``timer``."""

    def __init__(self, model, timer: Timer):
        self._m = model
        self._timer = timer
        self._in_ls = False

    def __getattr__(self, name):
        return getattr(self._m, name)

    def _timed(self, phase, fn, *a):
        t = CLOCK()
        out = fn(*a)
        dt = CLOCK() - t
        self._timer.add(phase, dt)
        return out, dt

    def derivatives(self, X, U):
        out, dt = self._timed("linearise", self._m.derivatives, X, U)
        self._timer.last_pass = dt
        return out

    def forward(self, *a):
        return self._timed("forward", self._m.forward, *a)[0]

    def optimality(self, *a):  # the optional cheap optimality test (E7 without derivatives), in "kkt"
        out, dt = self._timed("kkt", self._m.optimality, *a)
        self._timer.last_pass = dt  # a converged solve's last check may be this call alone
        return out

    def cost(self, X, U):
        return self._timed("ls_cost", self._m.cost, X, U)[0] if self._in_ls else self._m.cost(X, U)


class TimedSolver:
    """Wraps an ``IpddpSolver`` instance's named steps with timers (instance attributes, so the
    class is untouched)."""

    def __init__(self, solver, timer: Timer):
        self.s = solver
        self.timer = timer
        for name, phase in (("_initial_iterate", "initial"), ("_result", "result")):
            setattr(solver, name, self._wrap(getattr(solver, name), phase))
        solver._backward = self._wrap_pass(solver._backward, "backward")
        if hasattr(solver, "_kkt_error"):  # the adjoint optimality error (E7 of core.solver.ipddp), if the code has it
            solver._kkt_error = self._wrap_pass(solver._kkt_error, "kkt")
        ls = solver._line_search

        def line_search(model, it, gains):
            model._in_ls = True
            f0, c0 = timer.t["forward"], timer.t["ls_cost"]
            t = CLOCK()
            out = ls(model, it, gains)
            dt = CLOCK() - t
            model._in_ls = False
            timer.add("ls_other", dt - (timer.t["forward"] - f0) - (timer.t["ls_cost"] - c0))
            return out

        solver._line_search = line_search

    def _wrap_pass(self, fn, phase):
        """``fn`` timed into ``phase`` and into the current pass (``Timer.last_pass``)."""
        timer = self.timer

        def timed(*a):
            t = CLOCK()
            out = fn(*a)
            dt = CLOCK() - t
            timer.add(phase, dt)
            timer.last_pass += dt
            return out

        return timed

    def _wrap(self, fn, phase):
        def w(*a, **k):
            t = CLOCK()
            out = fn(*a, **k)
            self.timer.add(phase, CLOCK() - t)
            return out
        return w


def closed_loop(code: Code, name: str, steps: int, instrumented: bool, build: str = "factory"):
    """One receding horizon of ``steps`` MPC steps. Returns (step times [s], iterations, plans U
    (steps, N, 4), Timer or None)."""
    P = code.params.QuadrotorParams()
    mdl = code.quad.QuadrotorModel(P)
    make, done = code.instance(name, build)
    cold = code.ipddp.IpddpSolver(code.ipddp.IpddpOptions(tol=1e-7))
    warm = code.ipddp.IpddpSolver(code.ipddp.IpddpOptions(tol=1e-4, max_iter=30))
    timer = Timer() if instrumented else None
    if instrumented:
        TimedSolver(warm, timer)
    x = code.params.hover_state(X0)
    res = cold.solve(make(x))
    times, its, plans = np.empty(steps), np.empty(steps, int), np.empty((steps, N, 4))
    rows = []  # instrumented: per step, the phases [s] (PHASES order, then convergence_check)
    for i in range(steps):
        if instrumented:
            before = dict(timer.t)
            calls0 = dict(timer.calls)
            timer.last_pass = 0.0
        t0 = CLOCK()
        ws = code.warmstart.shifted_warm_start(res, MPC_DT, DT, mu_floor=MU_FLOOR)
        t1 = CLOCK()
        ocp = make(x)
        t2 = CLOCK()
        res = warm.solve(TimedModel(ocp, timer) if instrumented else ocp, warm=ws)
        if done is not None:
            done(ocp)
        t3 = CLOCK()
        times[i], its[i], plans[i] = t3 - t0, res.iterations, res.U
        if instrumented:
            d = {k: timer.t[k] - before[k] for k in timer.t}
            d["shift"], d["build"] = t1 - t0, t2 - t1
            d["overhead"] = (t3 - t2) - sum(d[p] for p in PHASES if p not in ("shift", "build", "overhead"))
            d["convergence_check"] = timer.last_pass if res.status == "converged" else 0.0
            rows.append([d[p] for p in PHASES] + [d["convergence_check"]]
                        + [1e-6 * (timer.calls[k] - calls0[k]) for k in ("linearise", "backward", "forward")])
        u = np.clip(res.U[0], P.u_min, P.u_max)
        for _ in range(SUBSTEPS):
            x = mdl.step(x, u, MPC_DT / SUBSTEPS)
    if instrumented:
        timer = np.array(rows)
    return times, its, plans, timer


def summary(times, its, timers, steps_instr) -> dict:
    t = np.concatenate(times) * 1e3
    it = np.concatenate(its)
    out = {"step_ms": {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "max": float(t.max()),
                       "n": int(t.size)},
           "iterations": {"median": float(np.median(it)), "mean": float(it.mean()),
                          "histogram": np.bincount(it).tolist()}}
    if timers:
        ph = np.concatenate(timers) * 1e6  # (steps, phases) [us]
        names = list(PHASES) + ["convergence_check"]  # then three call counts
        out["phases_us_per_step_median"] = {k: float(np.median(ph[:, j])) for j, k in enumerate(names)}
        out["phases_us_per_step_mean"] = {k: float(ph[:, j].mean()) for j, k in enumerate(names)}
        out["instrumented_step_us"] = {"median": float(np.median(ph[:, :len(PHASES)].sum(axis=1))),
                                       "mean": float(ph[:, :len(PHASES)].sum(axis=1).mean())}
        calls = np.rint(ph[:, -3:]).sum(axis=0)  # stored as 1e-6 per call, so that the [us] scaling gives counts
        out["calls_per_step"] = {k: float(c / ph.shape[0]) for k, c in zip(("linearise", "backward", "forward"), calls)}
        counted = ("linearise", "backward", "forward")
        out["us_per_call_mean"] = {k: float(ph[:, PHASES.index(k)].sum() / max(c, 1)) for k, c in zip(counted, calls)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200, help="MPC steps per receding horizon (default 200 = 2 s)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--baseline", default=None, help="git revision to compare with, in the same process")
    ap.add_argument("--instances", nargs="+", default=["B4", "B4-obs"], choices=["B4", "B4-obs"])
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                    help="wall: time.perf_counter (default); cpu: time.thread_time (this thread's CPU time)")
    ap.add_argument("--build", choices=["factory", "direct"], default="factory",
                    help="factory: problems built as the MPC builds them (default); direct: a new QuadrotorOcp "
                         "with its own kernels per step (the B4 step up to round four)")
    ap.add_argument("--compare-build", action="store_true",
                    help="instead of --baseline: the working tree's code with the direct and the factory build, "
                         "interleaved (ratio factory / direct)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.compare_build and args.baseline:
        ap.error("--compare-build and --baseline exclude each other")
    global CLOCK
    CLOCK = time.thread_time if args.clock == "cpu" else time.perf_counter
    if args.steps < 2 or args.rounds < 1:
        ap.error("--steps must be >= 2 and --rounds >= 1")
    started = _meta.start()
    codes = [Code("dampc_drake.core", "current", args.build)]
    tmp = None
    if args.baseline:
        tmp = tempfile.TemporaryDirectory()
        codes.insert(0, Code(baseline_package(args.baseline, Path(tmp.name)), f"baseline {args.baseline}", args.build))
    if args.compare_build:  # the working tree's code with both builds: "baseline" direct, "current" factory
        codes = [Code("dampc_drake.core", "direct build", "direct"), Code("dampc_drake.core", "factory build")]
    for c in codes:  # compile / warm (not timed)
        for name in args.instances:
            closed_loop(c, name, 5, True, c.build)
    raw = {(c.label, n): {"t": [], "it": [], "tm": [], "U": None} for c in codes for n in args.instances}
    for _ in range(args.rounds):
        for name in args.instances:
            for instrumented in (False, True):
                for c in codes:
                    t, it, U, tm = closed_loop(c, name, args.steps, instrumented, c.build)
                    r = raw[(c.label, name)]
                    if instrumented:
                        r["tm"].append(tm)
                    else:
                        r["t"].append(t)
                        r["it"].append(it)
                        r["U"] = U
    out = {"instances": {}}
    for name in args.instances:
        row = {}
        for c in codes:
            r = raw[(c.label, name)]
            row[c.label] = summary(r["t"], r["it"], r["tm"], args.rounds * args.steps)
        if len(codes) == 2:
            b, cur = (raw[(c.label, name)] for c in codes)
            row["max_plan_difference"] = float(np.abs(b["U"] - cur["U"]).max())
            row["median_ratio_current_over_baseline"] = (row[codes[1].label]["step_ms"]["median"]
                                                         / row[codes[0].label]["step_ms"]["median"])
            row["p95_ratio_current_over_baseline"] = (row[codes[1].label]["step_ms"]["p95"]
                                                      / row[codes[0].label]["step_ms"]["p95"])
        out["instances"][name] = row
    out["_meta"] = _meta.run_meta(started, steps=args.steps, rounds=args.rounds, baseline=args.baseline,
                                 clock=args.clock, build="both" if args.compare_build else args.build)
    for name, row in out["instances"].items():
        print(f"== {name}")
        for c in codes:
            s = row[c.label]
            print(f"  {c.label:24s} step median {s['step_ms']['median']:.3f} ms  p95 {s['step_ms']['p95']:.3f} ms  "
                  f"iterations median {s['iterations']['median']:.0f} mean {s['iterations']['mean']:.2f} "
                  f"histogram {s['iterations']['histogram']}")
            for stat in ("median", "mean"):
                ph = s[f"phases_us_per_step_{stat}"]
                print(f"    us/step {stat:6s}: " + "  ".join(f"{k} {ph[k]:.1f}" for k in PHASES)
                      + f"  | step {s['instrumented_step_us'][stat]:.1f} (convergence_check {ph['convergence_check']:.1f})")
            print("    calls per step: " + "  ".join(f"{k} {v:.2f}" for k, v in s["calls_per_step"].items())
                  + ";  us per call (mean): " + "  ".join(f"{k} {v:.1f}" for k, v in s["us_per_call_mean"].items()))
        if len(codes) == 2:
            print(f"  ratio current/baseline: median {row['median_ratio_current_over_baseline']:.3f}, p95 "
                  f"{row['p95_ratio_current_over_baseline']:.3f}; max plan difference {row['max_plan_difference']:.2e}")
    print(f"clock: {args.clock}; load average (1/5/15 min):", out["_meta"].get("loadavg_start"), "->", out["_meta"]["loadavg_end"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
