"""Receding-horizon controller logic shared by vanilla MPC and DA-MPC (plain numpy, no Drake).

Problem 1 (vanilla MPC): the OCP starts from the measured plant state and its model has no
disturbance. Problem 2 (DA-MPC, eq. 37): the OCP starts from the NDOB's nominal state x_n
(eq. 37c), its model includes the current estimate d_hat (eq. 37b) and obstacle constraints are
tightened by the radius of the set S of eq. 45 (eq. 37e).

The estimate is the body-frame generalized force of eq. 46. ``MpcSettings.held_frame`` says how
the OCP holds it over the horizon: ``"body"`` holds the generalised force itself (eq. 37b, the
paper; it turns with the predicted attitude), ``"world"`` rotates it once with the attitude of the
OCP's start state and holds that world wrench (a wind-like disturbance does not turn with the
body). The ideal loop keeps ``world`` (its published numbers); the realistic preset uses ``body``
(``dampc_drake/realism.py``).

Safe behaviour (documented, tested): if the start state is not finite, or the solve fails, the
controller holds the last good input (the shifted previous solution's first input), or hover
thrust clipped to the box when there is none, and reports status ``failed``; the warm start is
then the shifted (finite) failed iterate, or hover when it is not finite.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .ipddp import IpddpOptions, IpddpSolver, WarmStart
from .lie import quat_to_rot
from .ocp import BENCHMARK_WEIGHTS, ObstacleConstraint, OcpResult, QuadrotorCostWeights, QuadrotorOcp
from .params import QuadrotorParams
from .quadrotor import QuadrotorModel
from .warmstart import shifted_warm_start

MODES = ("vanilla", "da")
HELD_FRAMES = ("world", "body")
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
    held_frame: str = "world"  # frame in which DA-MPC holds d_hat over the horizon: "world" | "body" (eq. 37b)

    def __post_init__(self):
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)) or self.N < 1:
            raise ValueError(f"MPC horizon N must be a positive integer, got {self.N!r}")
        if self.held_frame not in HELD_FRAMES:
            raise ValueError(f"held_frame must be one of {HELD_FRAMES}, got {self.held_frame!r}")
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

    @property
    def solver_options(self) -> IpddpOptions:
        return IpddpOptions(tol=self.tol, max_iter=self.max_iter, time_budget_s=self.time_budget_s)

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


class MpcController:
    """Pure MPC logic: ``step(x_start, t, warm, last_u, d_hat_B)`` returns an ``MpcStep``."""

    def __init__(self, settings: MpcSettings, reference, params: QuadrotorParams | None = None):
        self.settings = settings
        self.reference = reference  # profile with value(t) (3,) and velocity(t) (3,)
        self.params = params or QuadrotorParams()
        self.model = QuadrotorModel(self.params)
        self.solver = IpddpSolver(settings.solver_options)
        # the margin is whatever the settings say: the eq. 45 radius for DA-MPC, 0 for Problem 1
        # unless a caller deliberately gives it one (benchmarks/ablation_tightening.py)
        self.obstacles = settings.tightened_obstacles()
        self.hover = np.full(4, self.params.hover_thrust)

    def initial_plan(self, x0, t0: float = 0.0, max_iter: int = 200) -> MpcStep:
        """A converged cold solve from ``x0`` (the plan a vehicle computes before it starts), so
        that the first MPC tick is warm-started like every other one."""
        cold = IpddpSolver(IpddpOptions(tol=self.settings.tol, max_iter=max_iter))
        return self.step(x0, t0, None, solver=cold)

    def initial_warm_start(self) -> WarmStart:
        return WarmStart(U=np.tile(self.hover, (self.settings.N, 1)))

    def safe_input(self, last_u) -> np.ndarray:
        P = self.params
        u = self.hover if last_u is None or not np.all(np.isfinite(last_u)) else np.asarray(last_u, float)
        return np.clip(u, P.u_min, P.u_max)

    def horizon_reference(self, t: float):
        if self.settings.preview:
            ts = t + self.settings.knot_dt * np.arange(self.settings.N + 1)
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

    def build_ocp(self, x_start, t, d_hat_B=None) -> QuadrotorOcp:
        S = self.settings
        P, V = self.horizon_reference(t)
        d_W = d_B = None
        if S.mode == "da" and d_hat_B is not None:
            if S.held_frame == "body":  # eq. 37b: the generalised (body-frame) force is held
                d_B = np.asarray(d_hat_B, float)
            else:  # world: rotated once with the start attitude, then held in the world frame
                R = quat_to_rot(np.asarray(x_start[3:7], float))
                d_W = np.concatenate([R @ d_hat_B[:3], R @ d_hat_B[3:]])
        return QuadrotorOcp(x0=x_start, p_ref=P, v_ref=V, N=S.N, dt=S.knot_dt, params=self.params,
                            weights=S.weights, d_W=d_W, obstacles=self.obstacles, d_B=d_B)

    def step(self, x_start, t, warm: WarmStart | None, last_u=None, d_hat_B=None,
             solver: IpddpSolver | None = None) -> MpcStep:
        S = self.settings
        x_start = np.asarray(x_start, float)
        ok_state = x_start.shape == (13,) and np.all(np.isfinite(x_start)) and np.linalg.norm(x_start[3:7]) > 0.5
        if d_hat_B is not None and not np.all(np.isfinite(d_hat_B)):
            ok_state = False
        if not ok_state:
            u = self.safe_input(last_u)
            return MpcStep(u=u, x_pred=np.full(13, np.nan), warm=self.initial_warm_start(), status="unsafe_state",
                           iterations=0, solve_time_s=0.0, cost=np.nan)
        ocp = self.build_ocp(x_start, t, d_hat_B)
        if warm is None or warm.U.shape != (S.N, 4) or (warm.s is not None and warm.s.shape[1] != ocp.nc):
            warm = self.initial_warm_start()
        res: OcpResult = (solver or self.solver).solve(ocp, warm=warm)
        if res.status == "failed" or not np.all(np.isfinite(res.U)):
            u = self.safe_input(last_u)
            # keep a finite (e.g. slightly violating) iterate as the next warm start: near an
            # obstacle it still goes around it, a hover guess would not
            finite = np.all(np.isfinite(res.U)) and np.all(np.isfinite(res.s)) and np.all(np.isfinite(res.y))
            nxt = (shifted_warm_start(res, S.period, S.knot_dt, mu_floor=S.mu_floor) if finite
                   else self.initial_warm_start())
            return MpcStep(u=u, x_pred=self.model.step(x_start, u, S.period, d_W=ocp.d_W, d_B=ocp.d_B),
                           warm=nxt, status="failed", iterations=res.iterations,
                           solve_time_s=res.solve_time_s, cost=res.cost)
        u = np.clip(res.U[0], self.params.u_min, self.params.u_max)
        x_pred = self.model.step(x_start, u, S.period, d_W=ocp.d_W, d_B=ocp.d_B)
        nxt = shifted_warm_start(res, S.period, S.knot_dt, mu_floor=S.mu_floor)
        return MpcStep(u=u, x_pred=x_pred, warm=nxt, status=res.status, iterations=res.iterations,
                       solve_time_s=res.solve_time_s, cost=res.cost, X=res.X)
