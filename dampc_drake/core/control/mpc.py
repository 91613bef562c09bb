"""Receding-horizon controller logic shared by vanilla MPC and DA-MPC (plain numpy, no Drake).

Problem 1 (vanilla MPC): the OCP starts from the measured plant state and its model has no
disturbance. Problem 2 (DA-MPC, eq. 37): the OCP starts from the NDOB's nominal state x_n
(eq. 37c), its model includes the current estimate d_hat (eq. 37b) and obstacle constraints are
tightened by the radius of the set S of eq. 45 (eq. 37e).

The estimate is the body-frame generalized force of eq. 46. ``MpcSettings.held_frame`` says how
the OCP holds it over the horizon: ``"body"`` holds the generalised force itself (eq. 37b, the
paper; it turns with the predicted attitude), ``"world"`` rotates it once with the attitude of the
OCP's start state and holds that world wrench (a wind-like disturbance does not turn with the
body). The default is the paper's ``body`` (the scenario field ``held_estimate_frame``); the
README reports both on all four scenarios. Every scenario disturbance is world-fixed, so
``world`` favours DA-MPC there.

Recovery (documented, tested in ``tests/test_safety.py`` and ``tests/test_realistic_recovery.py``):

* a solve is *valid* when it converged, or when it stopped at the iteration or time cap with a
  finite iterate inside the input box that is *acceptably* converged (optimality error
  ``kkt_error <= accept_tol``, by default 100 x ``tol`` = 0.01, an "acceptable" level in the
  sense of interior-point solvers; ``kkt_error`` is the error of the solve's last
  linearisation) and violates the constraints no more than its warm start did; only a valid
  solve's first input is applied.
  Without the optimality test a capped iterate far from any KKT point was applied as a plan, and
  the next tick warm-started from it. In the realistic scenario 3 (eq. 45 radius 0.65 m: the two
  tightened spheres overlap and the reference runs through both; the noisy held estimate d_hat,
  eq. 37b, mostly its torque, moves the warm start's rollout a median 4 cm into the tightened
  margin at every tick) 713 of the first 1000 solves stopped at the 20-iteration cap, 488 of them
  with an optimality error above 1 (up to 1e6); at t = 4.2 and 4.4 s the applied iterates cost
  545 and 1736 where a cold solve from the same state finds 144 and 162, and the plans flipped
  the vehicle (90 deg tilt at t = 4.75 s, then a fall to z = -110 m) while every solve was
  reported valid. The level: the one capped solve of the ideal scenario 3 is at 0.002 (no
  capped solve of the four ideal runs is above 0.01, so their results are unchanged); with
  1000 x ``tol`` the realistic scenario 3 still accepted 191 plans at 0.01-0.1 between t = 2 and
  6.5 s and dived to z = -1.7 m at 60-90 deg tilt before it recovered. The price: a start inside
  an obstacle (``tests/test_safety.py``) now spends 8 of 150 ticks in the fallback, whose
  capped solves were at 0.01-0.08;
* after an invalid (failed, non-finite or worse-than-warm) solve the warm start is discarded and
  the problem is re-solved at once, cold: hover guess, fresh barrier and duals, up to
  ``cold_max_iter`` iterations (a *cold restart*);
* while no valid plan exists the controller applies the closed-loop fallback of
  ``core.control.fallback.HoverLqr`` from the measured state instead of an open-loop hold, and the next
  tick starts cold again. The fallback's set point is the last valid plan at the current time
  (position and velocity interpolated between its knots; its last knot at rest once the plan
  has run out), which was clear of the obstacles, or the reference when there was never a plan.
  Tracking the reference instead would fly an obstacle-unaware law straight at the obstacle the
  plan was going around (measured in scenario 3: clearance -0.42 m);
* a start state that violates an obstacle constraint (inside the tightened margin, or inside the
  obstacle) is solved with the infeasible-start relaxation of ``core.solver.ocp.start_relaxation``;
* a non-finite start state: the fallback from the measured state when that is finite, else the
  last input (hover when there is none), status ``unsafe_state``.

Warm start (``MpcSettings.warm_start``): ``"shift"`` gives the solver the previous plan's inputs
shifted by the elapsed fraction of a knot (``core.solver.warmstart.shifted_warm_start``);
``"feedback"`` rolls the shifted plan forward from the new start state with the plan's feedback
gains, ``u_k = clip(u_k^prev + K_k (x_k ⊖ x_k^prev), box)`` (``core.solver.warmstart.feedback_rollout``),
so that the noise in the start state and in d_hat does not carry the warm start open loop into
the tightened margin (its solvers run with ``IpddpOptions.final_gains``, so that the gains are
those at the plan also when a solve converges without a step). The default is ``"shift"``: ``"feedback"`` helped DA-MPC in the realistic
scenarios 3 and 4 but lost vanilla MPC in the realistic scenario 4 and makes two solves fail
after leaving the obstacle in ``tests/test_safety.py`` (measurements in ``docs/realism.md``).
``MpcSettings.fallback_filter`` (default off, same document) adds the obstacle safety filter of
``core.control.fallback`` (a control-barrier-function projection of the LQR's reference) to the
fallback, with the un-tightened obstacles (grown by the vehicle radius).

Each tick reports whether the fallback was applied and whether a cold restart was done
(``MpcStep.fallback``, ``MpcStep.cold_restart``); the metrics count them.

Tick. Everything a tick carries to the next is in its ``WarmStart`` (in the Drake Context,
``systems/mpc_system.py``); the controller object holds only constants built once in its
constructor: the problem factory ``ocp_factory`` (``core.solver.ocp.QuadrotorOcpFactory``: the static
fields of the tick's ``QuadrotorOcp`` validated once, the per-tick arrays checked by one compiled
pass), the knot time offsets, the input box, the model arrays of the one-period prediction and
read-only zero arrays. A tick's start state and held estimate are checked by one compiled call
(``_start_ok``), the applied input clipped by one (``_clipped_row``), and the prediction x_pred calls
the RK4 kernel directly; each gives the numbers of the numpy / ``QuadrotorModel`` calls it
replaces, bit for bit (``tests/test_ocp_factory.py``), and any argument outside the usual types
takes the previous, checked path.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .fallback import HoverLqr
from ..solver.ipddp import IpddpOptions, IpddpSolver, WarmStart
from ..model.lie import quat_to_rot
from ..solver.ocp import (INTERSAMPLE_METHOD, RECOVERY_DEAD_TIME, RECOVERY_EPS, ObstacleConstraint, OcpResult,
                  QuadrotorCostWeights, QuadrotorOcp, QuadrotorOcpFactory, no_start_violation,
                  obstacle_columns, relaxation_from_profile, relaxation_profile)
from ..model.params import QuadrotorParams
from ..model.quadrotor import QuadrotorModel
from ..model.quadrotor import step as _step_kernel
from ..profiles import PiecewiseConstantReference
from ..profiles.base import _Profile, _Reference, _piece_at
from ..solver.warmstart import FeedbackWarmStart, feedback_rollout, feedback_warm_start, shifted_warm_start

MODES = ("vanilla", "da")
HELD_FRAMES = ("world", "body")
WARM_STARTS = ("shift", "feedback")
STATUS_CODES = {"converged": 0, "iteration_cap": 1, "time_cap": 2, "failed": 3, "unsafe_state": 4}

# The MPC cost used by every controller in the scenarios: written once, here.
MPC_WEIGHTS = QuadrotorCostWeights(
    Wp=(10.0, 10.0, 10.0), Wv=(1.0, 1.0, 1.0), Ww=(0.1, 0.1, 0.1), Watt=(0.0, 0.0, 0.0),
    Wu=(0.01, 0.01, 0.01, 0.01), WpN=(100.0, 100.0, 100.0), WvN=(10.0, 10.0, 10.0))


@dataclass(frozen=True)
class MpcSettings:
    """Settings of one MPC controller. Identical for the compared controllers except ``mode``."""

    mode: str = "vanilla"  # "vanilla" (Problem 1) | "da" (Problem 2)
    period: float = 0.002  # s, MPC update period (500 Hz; 200 Hz with state constraints)
    N: int = 20  # knots
    knot_dt: float = 0.05  # s
    weights: QuadrotorCostWeights = MPC_WEIGHTS
    tol: float = 1e-4  # KKT tolerance per solve
    max_iter: int = 20  # iteration cap per solve (deterministic; no wall-time cap by default)
    time_budget_s: float | None = None
    mu_floor: float = 1e-4  # barrier floor for warm starts
    obstacles: tuple = ()  # ObstacleConstraint, un-tightened
    tightening: float = 0.0  # m, added to every obstacle radius (DA-MPC: eq. 45 radius)
    preview: bool = True  # False: hold the current reference over the horizon (set-point regulation)
    intersample: bool = True  # obstacle constraints also between knots (core.solver.ocp, "Between knots")
    intersample_method: str = INTERSAMPLE_METHOD  # "midpoint" | "segment" (core.solver.ocp)
    cold_max_iter: int = 50  # iteration cap of a cold restart after an invalid solve
    accept_tol: float | None = None  # optimality error a capped solve must reach to be applied; None: 100 tol
    fault_windows: tuple = ()  # ((t0, t1), ...) [s]: every solve in [t0, t1) is forced to fail (fault injection)
    held_frame: str = "body"  # frame in which DA-MPC holds d_hat over the horizon: "body" (eq. 37b) | "world"
    warm_start: str = "shift"  # "shift": the previous inputs shifted | "feedback": closed-loop (module docstring)
    fallback_filter: bool = False  # the fallback's obstacle safety filter (core.control.fallback)

    def __post_init__(self):
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)) or self.N < 1:
            raise ValueError(f"MPC horizon N must be a positive integer, got {self.N!r}")
        if self.held_frame not in HELD_FRAMES:
            raise ValueError(f"held_frame must be one of {HELD_FRAMES}, got {self.held_frame!r}")
        if self.warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {self.warm_start!r}")
        if self.mode not in MODES:
            raise ValueError(f"MPC mode must be one of {MODES}, got {self.mode!r}")
        if not (np.isfinite(self.period) and self.period > 0):
            raise ValueError(f"MPC period must be > 0 [s], got {self.period!r}")
        if not (np.isfinite(self.knot_dt) and self.knot_dt >= self.period):
            raise ValueError(f"knot_dt must be >= period, got knot_dt={self.knot_dt!r}, period={self.period!r}")
        if not (np.isfinite(self.tightening) and self.tightening >= 0):
            raise ValueError(f"tightening must be >= 0 [m], got {self.tightening!r}")
        for o in self.obstacles:
            if not isinstance(o, ObstacleConstraint):
                raise ValueError(f"obstacles must be ObstacleConstraint, got {o!r}")
        if isinstance(self.cold_max_iter, bool) or not isinstance(self.cold_max_iter, (int, np.integer)) \
                or self.cold_max_iter < 1:
            raise ValueError(f"cold_max_iter must be a positive integer, got {self.cold_max_iter!r}")
        if self.accept_tol is not None and not (np.isfinite(self.accept_tol) and self.accept_tol >= self.tol):
            raise ValueError(f"accept_tol must be >= tol or None, got {self.accept_tol!r}")
        windows = tuple(tuple(float(v) for v in w) for w in self.fault_windows)
        if any(len(w) != 2 or not (np.isfinite(w[0]) and np.isfinite(w[1]) and w[0] < w[1]) for w in windows):
            raise ValueError(f"fault_windows must be (t0, t1) pairs with t0 < t1, got {self.fault_windows!r}")
        object.__setattr__(self, "fault_windows", windows)

    @property
    def solver_options(self) -> IpddpOptions:
        return IpddpOptions(tol=self.tol, max_iter=self.max_iter, time_budget_s=self.time_budget_s,
                            fail_on_violation=False, final_gains=self.warm_start == "feedback")

    @property
    def acceptable_kkt(self) -> float:
        """Optimality error up to which a capped solve may be applied (module docstring)."""
        return 100.0 * self.tol if self.accept_tol is None else float(self.accept_tol)

    def faulted(self, t: float) -> bool:
        return any(t0 <= t < t1 for t0, t1 in self.fault_windows)

    def tightened_obstacles(self) -> tuple:
        return tuple(o.with_margin(o.margin + self.tightening) for o in self.obstacles)


@dataclass(frozen=True)
class MpcStep:
    """Output of one MPC tick."""

    u: np.ndarray  # (4,) input to hold until the next tick
    x_pred: np.ndarray  # (13,) model prediction of the state one period ahead (eq. 40)
    warm: WarmStart  # warm start for the next tick
    status: str
    iterations: int
    solve_time_s: float
    cost: float
    X: np.ndarray | None = None  # (N+1, 13) predicted trajectory (None on failure)
    fallback: bool = False  # the input is the closed-loop fallback's (no valid plan)
    cold_restart: bool = False  # this tick solved cold (warm start discarded after an invalid solve)

    @classmethod
    def _of(cls, u, x_pred, warm, status, iterations, solve_time_s, cost, X, cold_restart) -> "MpcStep":
        """``MpcStep(...)`` of a tick that applied its plan (fallback False), without the frozen
        dataclass's per-field ``object.__setattr__`` (the same fields and values)."""
        st = object.__new__(cls)
        st.__dict__.update(u=u, x_pred=x_pred, warm=warm, status=status, iterations=iterations,
                           solve_time_s=solve_time_s, cost=cost, X=X, fallback=False, cold_restart=cold_restart)
        return st


def _usable_state(x: np.ndarray) -> bool:
    """A state the controller can plan (or fall back) from: 13 finite numbers, a quaternion that
    normalises (norm > 0.5)."""
    if x.shape != (13,):
        return False
    if x.dtype == np.float64:
        return _state_ok(x)
    return bool(np.all(np.isfinite(x))) and np.linalg.norm(x[3:7]) > 0.5


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _state_ok(x):
    """``_usable_state`` of a float (13,) x in one compiled call (run at every MPC tick)."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6]) > 0.5


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _start_ok(x, d):
    """``_usable_state(x)`` of a float (13,) x and d (6,) finite, in one compiled call (the check
    of every tick's start state and held estimate)."""
    for i in range(d.shape[0]):
        if not np.isfinite(d[i]):
            return False
    return _state_ok(x)


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _clipped_row(U, lo, hi):
    """``np.clip(U[0], lo, hi)`` (a new (nu,) array) with numpy's result element by element: lo
    where u < lo, hi where u > hi, else u itself (so NaN stays NaN and -0.0 at lo = 0.0 stays -0.0;
    ``tests/test_ocp_factory.py``)."""
    out = np.empty(U.shape[1])
    for i in range(U.shape[1]):
        u = U[0, i]
        if u < lo:
            u = lo
        elif u > hi:
            u = hi
        out[i] = u
    return out


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _plan_ok(U, X, u_lo, u_hi):
    """The plan checks of ``MpcController.valid`` in one compiled call: X and U finite, U inside
    [u_lo, u_hi] to 1e-9 (every tick's solve goes through them)."""
    for k in range(X.shape[0]):
        for i in range(X.shape[1]):
            if not np.isfinite(X[k, i]):
                return False
    for k in range(U.shape[0]):
        for i in range(U.shape[1]):
            u = U[k, i]
            if not np.isfinite(u) or u < u_lo - 1e-9 or u > u_hi + 1e-9:
                return False
    return True


class MpcController:
    """Pure MPC logic: ``step(x_start, t, warm, last_u, d_hat_B)`` returns an ``MpcStep``."""

    def __init__(self, settings: MpcSettings, reference, params: QuadrotorParams):
        self.settings = settings
        self.reference = reference  # profile with value(t) (3,) and velocity(t) (3,)
        self.params = params
        self.model = QuadrotorModel(self.params)
        self.solver = IpddpSolver(settings.solver_options)
        self.cold_solver = IpddpSolver(dataclasses.replace(settings.solver_options, max_iter=settings.cold_max_iter))
        self._fallback = None  # HoverLqr, built at its first use (see ``fallback``)
        # the margin is whatever the settings say: the eq. 45 radius for DA-MPC, 0 for Problem 1
        # unless a caller deliberately gives it one (benchmarks/ablation_tightening.py)
        self.obstacles = settings.tightened_obstacles()
        self.hover = np.full(4, self.params.hover_thrust)
        # a set point's reference.value (its scalar path, core/profiles/base.py)
        self._ref_value = reference.value if type(reference) is PiecewiseConstantReference else None
        # The per-controller constants of the tick (module docstring, "Tick"): the problem factory
        # (the static OCP fields validated once) and what the tick would otherwise recompute.
        self.ocp_factory = QuadrotorOcpFactory(settings.N, settings.knot_dt, params, settings.weights,
                                               self.obstacles, settings.intersample, settings.intersample_method)
        # recovery_profile returned None: no constraint is violated at the start, so the
        # relaxation ``core.solver.ocp.start_relaxation`` would compute is all zeros (a constant, never
        # written: QuadrotorOcp only reads it)
        self._no_relax = self.ocp_factory.zero_relax
        self._obstacle_columns = obstacle_columns(self.obstacles)
        self._knot_times = settings.knot_dt * np.arange(settings.N + 1)  # t + this: the knot times
        self._u_lo, self._u_hi = float(params.u_min), float(params.u_max)
        self._period = float(settings.period)
        self._has_yaw = bool(getattr(reference, "has_yaw", False))
        self._set_points = {}  # piece index -> (N+1, 3) reference rows of a held set point (constants)
        self._model_arrays = self.model.arrays  # (the arrays of QuadrotorModel.step, for the prediction)
        self._no_d = np.zeros(6)  # the held estimate's check without one (read only)
        # per-tick constants of ``step`` (the settings are frozen)
        self._faults = bool(settings.fault_windows)
        self._feedback = settings.warm_start == "feedback"
        self._shift = feedback_warm_start if self._feedback else shifted_warm_start
        self._warm_shape = (settings.N, 4)
        ref_type = type(reference)
        # a reference whose values / velocities are the base classes' checked wrappers of _values /
        # _velocities (core/profiles/base.py): the tick calls those directly with its finite knot times
        self._ref_direct = (isinstance(reference, _Reference) and ref_type.values is _Profile.values
                            and ref_type.velocities is _Reference.velocities)

    @property
    def fallback(self) -> HoverLqr:
        """The closed-loop fallback law, built when first needed: most runs never fall back, and
        its construction compiles the step Jacobian kernel (``core.model.quadrotor.step_jac``,
        a third of a fresh install's numba compile time) that nothing else in the loop uses."""
        if self._fallback is None:
            self._fallback = HoverLqr(self.params, self.settings.weights, self.settings.period,
                                      obstacles=self.settings.obstacles if self.settings.fallback_filter else ())
        return self._fallback

    def initial_plan(self, x0, t0: float = 0.0, max_iter: int = 200) -> MpcStep:
        """A converged cold solve from ``x0`` (the plan a vehicle computes before it starts), so
        that the first MPC tick is warm-started like every other one."""
        # (no time cap, and a violating result is failed: this plan is computed before the start)
        cold = IpddpSolver(dataclasses.replace(self.settings.solver_options, max_iter=max_iter, time_budget_s=None,
                                               fail_on_violation=True))
        return self.step(x0, t0, None, solver=cold)

    def initial_warm_start(self) -> WarmStart:
        return WarmStart(U=np.tile(self.hover, (self.settings.N, 1)))

    def safe_input(self, last_u) -> np.ndarray:
        P = self.params
        u = self.hover if last_u is None or not np.all(np.isfinite(last_u)) else np.asarray(last_u, float)
        return np.clip(u, P.u_min, P.u_max)

    def horizon_reference(self, t: float):
        """(P, V): reference positions and velocities (N+1, 3) at the horizon's knots from t."""
        P, V = self._horizon(t)
        return P.copy(), (np.zeros((self.settings.N + 1, 3)) if V is None else V)  # (the caller's own P)

    def _horizon(self, t: float):
        """``horizon_reference`` with V None for a zero velocity reference of a held set point."""
        if self._ref_value is not None and not self.settings.preview:
            # a held set point: the same rows as values() / velocities() of N + 1 equal times, one
            # constant (N+1, 3) array per piece of the reference (read only: the OCP only reads p_ref)
            if t.__class__ is float and math.isfinite(t):
                ref = self.reference
                i = _piece_at(ref.times, t)  # as PiecewiseConstantReference._value
                P = self._set_points.get(i)
                if P is None:
                    P = self._set_points[i] = np.empty((self.settings.N + 1, 3))
                    P[:] = np.array(ref.positions[i])
                return P, None
            P = np.empty((self.settings.N + 1, 3))
            P[:] = self._ref_value(t)
            return P, None
        if self.settings.preview:
            ts = t + self._knot_times
            if self._ref_direct and math.isfinite(t):  # finite knot times: the checks of values() pass
                ref = self.reference
                return ref._values(ts), ref._velocities(ts)
        else:  # a set point changes without warning: the MPC must not see it coming
            ts = np.full(self.settings.N + 1, float(t))
        ref = self.reference
        if hasattr(ref, "values"):
            P = np.asarray(ref.values(ts), float)
        else:
            P = np.array([ref.value(s) for s in ts])
        if hasattr(ref, "velocities"):
            V = np.asarray(ref.velocities(ts), float)
        elif hasattr(ref, "velocity"):
            V = np.array([ref.velocity(s) for s in ts])
        else:
            V = np.zeros_like(P)
        return P, V

    def horizon_attitude(self, t: float):
        """(N+1, 4) reference attitudes at the knots when the reference has a yaw
        (``core.profiles.WaypointReference.attitudes``), else None (the OCP's cost then is the
        paper's; ``core.solver.ocp.QuadrotorOcp.q_ref``)."""
        if not self._has_yaw:
            return None
        S = self.settings
        ts = t + self._knot_times if S.preview else np.full(S.N + 1, float(t))
        return np.asarray(self.reference.attitudes(ts), float)

    def recovery_profile(self, x_start, t: float, warm: WarmStart | None):
        """(profile, anchor time) of the infeasible-start relaxation for a solve from ``x_start``
        at t: the warm start's anchored profile while the vehicle is inside it, a new one
        (``core.solver.ocp.relaxation_profile``; with the dead time only when there is neither an episode
        going on nor a previous plan, i.e. the vehicle may still have to tilt) otherwise,
        None when no constraint is violated."""
        S = self.settings
        if not self.obstacles:
            return None, float("nan")
        if x_start.__class__ is np.ndarray and x_start.dtype == np.float64 and x_start.shape == (13,) \
                and x_start.flags.c_contiguous and no_start_violation(x_start, *self._obstacle_columns):
            return None, float("nan")  # (the usual tick: relaxation_profile's all-clear in one compiled call)
        active = warm is not None and warm.recovery is not None
        flying = warm is not None and warm.plan_X is not None  # a plan exists: the thrust is already pointed
        fresh = relaxation_profile(x_start, self.obstacles, S.N, S.knot_dt,
                                   dead_time=0.0 if (active or flying) else RECOVERY_DEAD_TIME)
        if not np.any(fresh[:, 0] > 0):
            return None, float("nan")
        if not active:
            return fresh, float(t)
        prof, t0 = warm.recovery.copy(), float(warm.recovery_t0)
        now = relaxation_from_profile(prof, t - t0, 1, 0.0, True)[0]  # allowed violation now
        for j in np.flatnonzero(fresh[:, 0] > 0):
            if prof[j, 1] <= 0.0 or fresh[j, 0] + RECOVERY_EPS > now[j]:
                prof[j] = fresh[j]  # outside the anchored profile (or a new obstacle): re-anchor it
                prof[j, 3] += t - t0  # ... at time t, expressed relative to the common anchor t0
        prof[fresh[:, 0] <= 0] = 0.0  # constraints no longer violated: done
        return prof, t0

    def build_ocp(self, x_start, t, d_hat_B=None, recovery=None, recovery_t0: float = float("nan")) -> QuadrotorOcp:
        """The tick's problem (Problem 1 / 2), built by ``ocp_factory`` (``core.solver.ocp.QuadrotorOcpFactory``:
        the fields of ``QuadrotorOcp(...)`` with these arguments, the static ones validated once)."""
        S = self.settings
        P, V = self._horizon(t)
        d_W = d_B = None
        if S.mode == "da" and d_hat_B is not None:
            if S.held_frame == "body":  # eq. 37b: the generalised (body-frame) force is held
                d_B = np.asarray(d_hat_B, float)
            else:  # world: rotated once with the start attitude, then held in the world frame
                R = quat_to_rot(np.asarray(x_start[3:7], float))
                d_W = np.concatenate([R @ d_hat_B[:3], R @ d_hat_B[3:]])
        return self.ocp_factory.build(x_start, P, V, d_W=d_W, d_B=d_B,
                                      q_ref=self.horizon_attitude(t) if self._has_yaw else None,
                                      relax=self._no_relax if recovery is None else
                                      relaxation_from_profile(recovery, t - recovery_t0, S.N, S.knot_dt, S.intersample))

    def fallback_input(self, x, t: float, warm: WarmStart | None = None) -> np.ndarray:
        """The closed-loop fallback (``core.control.fallback.HoverLqr``) towards the last valid plan in
        ``warm`` at time t, or towards the reference without one (module docstring)."""
        if warm is not None and warm.plan_X is not None:
            X = warm.plan_X
            f = (t - warm.plan_t0) / self.settings.knot_dt
            N = X.shape[0] - 1
            if f >= N:
                return self.fallback.input(x, X[N, :3], np.zeros(3))
            k = int(np.clip(np.floor(f), 0, N - 1))
            a = float(np.clip(f - k, 0.0, 1.0))
            p = (1 - a) * X[k, :3] + a * X[k + 1, :3]
            v = (1 - a) * (quat_to_rot(X[k, 3:7]) @ X[k, 7:10]) + a * (quat_to_rot(X[k + 1, 3:7]) @ X[k + 1, 7:10])
            return self.fallback.input(x, p, v)
        p = np.asarray(self.reference.value(t), float)
        v = np.asarray(self.reference.velocity(t), float) if hasattr(self.reference, "velocity") else None
        if not self.settings.preview:
            v = None  # a set point: hold it
        return self.fallback.input(x, p, v)

    def _fallback_warm(self, warm: WarmStart | None, recovery=None, recovery_t0: float = float("nan")) -> WarmStart:
        """Cold warm start for the next tick that keeps the last valid plan for the fallback."""
        w = self.initial_warm_start()
        if warm is not None:
            w.plan_X, w.plan_t0 = warm.plan_X, warm.plan_t0
        w.recovery, w.recovery_t0 = recovery, recovery_t0
        return w

    def valid(self, res: OcpResult) -> bool:
        """Whether a solve's plan may be applied (module docstring)."""
        if res.status == "failed":
            return False
        if not _plan_ok(np.asarray(res.U, float), np.asarray(res.X, float), self._u_lo, self._u_hi):
            return False
        if res.status == "converged":
            return True
        # at the iteration / time cap: acceptably converged, and no more violating than the warm
        # start (to the solver's violation tolerance, 0.1 mm)
        if not (np.isfinite(res.kkt_error) and res.kkt_error <= self.settings.acceptable_kkt):
            return False
        return res.max_violation <= max(res.initial_violation, 0.0) + self.solver.options.violation_tol

    def step(self, x_start, t, warm: WarmStart | None, last_u=None, d_hat_B=None,
             solver: IpddpSolver | None = None, x_meas=None) -> MpcStep:
        """One MPC tick from ``x_start`` (the measured state, or DA-MPC's x_n) at time t.
        ``x_meas`` (13,): the measured state the fallback acts on (default ``x_start``)."""
        S = self.settings
        x_start = np.asarray(x_start, float)
        x_fb = x_start if x_meas is None else np.asarray(x_meas, float)
        d = self._no_d if d_hat_B is None else d_hat_B
        if x_start.shape == (13,) and (d is self._no_d or (d.__class__ is np.ndarray and d.dtype == np.float64
                                                            and d.shape == (6,) and d.flags.c_contiguous)):
            ok_state = _start_ok(x_start, d)  # (the usual tick: one compiled check)
        else:
            ok_state = _usable_state(x_start) and (d_hat_B is None or bool(np.all(np.isfinite(d_hat_B))))
        if not ok_state:
            fb_ok = _usable_state(x_fb)
            u = self.fallback_input(x_fb, t, warm) if fb_ok else self.safe_input(last_u)
            return MpcStep(u=u, x_pred=np.full(13, np.nan), warm=self._fallback_warm(warm),
                           status="unsafe_state", iterations=0, solve_time_s=0.0, cost=np.nan, fallback=fb_ok)
        recovery, recovery_t0 = self.recovery_profile(x_start, t, warm)
        ocp = self.build_ocp(x_start, t, d_hat_B, recovery, recovery_t0)
        faulted = self._faults and S.faulted(t)
        cold = warm is None or warm.s is None or warm.U.shape != self._warm_shape or warm.s.shape[1] != (
            self.ocp_factory.nc if ocp.__class__ is QuadrotorOcp else ocp.nc)  # (the factory's problems' nc)
        if not cold and self._feedback and isinstance(warm, FeedbackWarmStart) and warm.K is not None:
            warm = self.closed_loop_warm(ocp, warm)
        res = self._solve(solver or (self.cold_solver if cold else self.solver), ocp,
                          self.initial_warm_start() if cold else warm, faulted)
        iterations, solve_time = res.iterations, res.solve_time_s
        cold_restart = cold and solver is None
        ok = self.valid(res)
        if not ok and not cold:
            # discard the warm start: cold re-solve with a hover guess and a fresh barrier
            cold_restart = True
            res = self._solve(self.cold_solver, ocp, self.initial_warm_start(), faulted)
            iterations += res.iterations
            solve_time += res.solve_time_s
            ok = self.valid(res)
        if ocp.__class__ is QuadrotorOcp:
            # done with the problem: its kernels and scratch buffers go back to the factory for the
            # next tick's problem (QuadrotorOcp.release; nothing of this tick lives in them)
            ocp.release(True)
        else:
            release = getattr(ocp, "release", None)
            if release is not None:
                release()
        if not ok:
            u = self.fallback_input(x_fb, t, warm)
            return MpcStep(u=u, x_pred=self.model.step(x_start, u, S.period, d_W=ocp.d_W, d_B=ocp.d_B),
                           warm=self._fallback_warm(warm, recovery, recovery_t0), status="failed",
                           iterations=iterations,
                           solve_time_s=solve_time, cost=res.cost, fallback=True, cold_restart=cold_restart)
        U = res.U
        if ocp.__class__ is QuadrotorOcp and U.__class__ is np.ndarray and U.dtype == np.float64 and U.ndim == 2 \
                and U.flags.c_contiguous and x_start.flags.c_contiguous:
            # np.clip and QuadrotorModel.step without their per-call conversions (the same numbers)
            u = _clipped_row(U, self._u_lo, self._u_hi)
            x_pred = _step_kernel(x_start, u, ocp.d_W, ocp.d_B, self._period, *self._model_arrays)
        else:
            u = np.clip(res.U[0], self.params.u_min, self.params.u_max)
            x_pred = self.model.step(x_start, u, S.period, d_W=ocp.d_W, d_B=ocp.d_B)
        nxt = self._shift(res, S.period, S.knot_dt, S.mu_floor)
        nxt.plan_X, nxt.plan_t0 = res.X.copy(), float(t)
        nxt.recovery, nxt.recovery_t0 = recovery, recovery_t0
        return MpcStep._of(u, x_pred, nxt, res.status, iterations, solve_time, res.cost, res.X, cold_restart)

    @staticmethod
    def closed_loop_warm(ocp, warm: FeedbackWarmStart) -> WarmStart:
        """The warm start with its inputs replaced by the closed-loop rollout of the shifted
        previous plan from the OCP's start state (``core.solver.warmstart.feedback_rollout``);
        duals, slacks, barrier, gains and the kept plan unchanged (a new object: warm starts are never
        mutated)."""
        return WarmStart(U=feedback_rollout(ocp, warm.U, warm.X_nom, warm.K), s=warm.s, y=warm.y, mu=warm.mu,
                         plan_X=warm.plan_X, plan_t0=warm.plan_t0, recovery=warm.recovery,
                         recovery_t0=warm.recovery_t0, K=warm.K)

    @staticmethod
    def _solve(solver: IpddpSolver, ocp, warm: WarmStart, faulted: bool) -> OcpResult:
        if faulted:  # fault injection: the solve is reported failed without being run
            N = ocp.N
            return OcpResult(status="failed", X=np.full((N + 1, 13), np.nan), U=np.full((N, 4), np.nan),
                             s=np.full((N, ocp.nc), np.nan), y=np.full((N, ocp.nc), np.nan), mu=np.nan,
                             cost=np.nan, max_violation=np.inf, iterations=0, kkt_error=np.inf,
                             solve_time_s=0.0, message="fault injected")
        return solver.solve(ocp, warm=warm)
