"""Optimal control problem description (plain numpy, no Drake).

Shapes (N knots, nx raw state size, ndx tangent size, nu inputs, nc constraints per stage)::

    x0 (nx,)   X (N+1, nx)   U (N, nu)
    A (N, ndx, ndx)  B (N, ndx, nu)           dynamics Jacobians (tangent coordinates)
    lx (N, ndx) lu (N, nu) lxx (N, ndx, ndx) luu (N, nu, nu) lux (N, nu, ndx)
    c (N, nc) <= 0, cx (N, nc, ndx), cu (N, nc, nu)  stage constraints g(x_k, u_k, x_{k+1})

Stage k couples ``(x_k, u_k)``; a *state* constraint on ``x_{k+1}`` is imposed at stage k through
the dynamics (``dh/dx = h_x A_k``, ``dh/du = h_x B_k``), so knots 1..N are constrained and the fixed
initial state never is.

Two kinds of constraints:

* input boxes ``u_lo <= u <= u_hi``, handled with the *feasible* interior-point variant (the slack
  is eliminated, ``y = -c``), so every iterate, and hence every returned input, is inside the box;
* obstacles (``Sphere``, vertical ``Cylinder``) as ``r + margin - relax_k - dist_k <= 0``
  (a distance, so gradients have unit norm), handled with the *infeasible* variant (explicit
  slack ``y >= 0``, ``c + y = 0`` reached at convergence), so a warm start that cuts through an
  obstacle is admissible. ``dist_k`` is the distance of the knot p_{k+1} (``intersample`` False,
  the paper's setting) or, with ``intersample``, also of points between the knots (see "Between
  knots" below). ``relax_k`` is zero unless the start state already violates a
  constraint (see ``start_relaxation``).

Between knots. With constraints at the knots only, a plan whose knots are all clear may cut an
obstacle between two of them, and the closed loop does: in scenario 3 every controller cut the
obstacle surface by up to 1.8 mm between the 50 ms knots, also without disturbance. Two methods
are implemented (``intersample_method``):

* ``segment``: the distance from the obstacle to the chord [p_k, p_{k+1}] (closest point at
  segment parameter lam; its gradient is (1 - lam) n on p_k and lam n on p_{k+1}, envelope
  theorem). Exact for the chord, whatever the obstacle's size, but the closest point jumps
  between the chord's interior and its ends, and Gauss-Newton steps cycle: in the closed loop of
  scenario 3 (vanilla MPC, airframe radius) 487 of 2000 warm solves hit the 20-iteration cap.
* ``midpoint`` (the default): the knot p_{k+1} and the chord's midpoint, two smooth rows per
  obstacle and stage. Each half-chord then has both ends outside the grown radius R, so a point
  of the chord is at most R - sqrt(R^2 - (L/4)^2) inside (L the chord's length), against
  R - sqrt(R^2 - (L/2)^2) for knots only: about four times less, 0.1 mm at 1 m/s (L = 5 cm) with
  the airframe's R = 0.75 m. Not exact: an obstacle smaller than the knot spacing can still fit
  between a knot and a midpoint (use ``segment`` there). Same scenario: 1 of 2000 solves at the
  cap, min clearance -1.0 mm against -1.2 mm with ``segment`` (the rest is the disturbance:
  vanilla MPC has no margin).

The flown path deviates from the chord by its sagitta, a dt^2 / 8 for a lateral acceleration a
(0.3 mm at 1 m/s^2 and dt = 50 ms); the measured closed-loop clearances with every setting are
in README.md ("Obstacle safety"), and ``tests/test_safety.py`` checks plans whose knots are clear
but whose chord cuts an obstacle.

Every problem handed to the solver implements ``core.solver.ocp_model.OcpModel``. ``QuadrotorOcp`` does
so with the numba kernels of ``core.solver.quadrotor_eval`` (the fast path); its ``stage_cost``,
``total_cost``, ``constraint_values`` and ``reference_rollout`` are the plain numpy references the
tests compare the kernels with. Other robots: ``core.solver.generic_ocp.ManifoldOcp``.
``QuadrotorOcpFactory`` builds the MPC's problem of every tick with the static fields validated
once (the same field values as ``QuadrotorOcp(...)``, bit for bit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import ipddp_kernels as _kern
from ..model.lie import quat_log, quat_mul, quat_conj, quat_to_rot, state_difference, state_integrate
from ..model.params import QuadrotorParams
from ..model.quadrotor import QuadrotorModel

OBSTACLE_KINDS = ("sphere", "cylinder")
#: How obstacle constraints hold between knots (``QuadrotorOcp.intersample_mode``; kernel codes):
#: "knots" (0, the paper's), "segment" (1: the closest point of the chord), "midpoint" (2: the
#: knot and the chord's midpoint, two rows per obstacle).
INTERSAMPLE_MODES = {"knots": 0, "segment": 1, "midpoint": 2}
#: The method used when ``intersample`` is on (module docstring, "Between knots").
INTERSAMPLE_METHOD = "midpoint"


@dataclass(frozen=True)
class ObstacleConstraint:
    """A round obstacle the position must stay out of. Cylinder: vertical, infinite height."""

    kind: str  # "sphere" | "cylinder"
    center: tuple  # m, world frame (cylinder: z ignored)
    radius: float  # m
    margin: float = 0.0  # m, tightening added to the radius (eq. 37e / 45)

    def __post_init__(self):
        if self.kind not in OBSTACLE_KINDS:
            raise ValueError(f"obstacle kind must be one of {OBSTACLE_KINDS}, got {self.kind!r}")
        c = np.asarray(self.center, float)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"obstacle center must be 3 finite numbers, got {self.center!r}")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"obstacle radius must be > 0 [m], got {self.radius!r}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"obstacle margin must be >= 0 [m], got {self.margin!r}")
        object.__setattr__(self, "center", tuple(c.tolist()))

    def with_margin(self, margin: float) -> "ObstacleConstraint":
        return ObstacleConstraint(self.kind, self.center, self.radius, float(margin))

    def signed_distance(self, p) -> np.ndarray:
        """Distance from the (un-tightened) surface, > 0 outside. p (..., 3)."""
        p = np.asarray(p, float)
        d = p - np.asarray(self.center)
        if self.kind == "cylinder":
            d = d[..., :2]
        return np.linalg.norm(d, axis=-1) - self.radius


def segment_distance(pa, pb, center, cylinder: bool) -> np.ndarray:
    """Distance from ``center`` to the segments [pa, pb] (..., 3); a cylinder ignores z."""
    pa = np.asarray(pa, float)
    pb = np.asarray(pb, float)
    c = np.asarray(center, float)
    a = pa - c
    e = pb - pa
    if cylinder:
        a = a[..., :2]
        e = e[..., :2]
    ee = np.sum(e * e, axis=-1)
    lam = np.where(ee > 1e-18, -np.sum(a * e, axis=-1) / np.where(ee > 1e-18, ee, 1.0), 0.0)
    lam = np.clip(lam, 0.0, 1.0)
    return np.linalg.norm(a + lam[..., None] * e, axis=-1)


#: Infeasible-start relaxation (``start_relaxation``): the acceleration [m/s^2] the plan may need
#: to leave a violated constraint, the floor of the recovery time [s] and the extra room [m] that
#: keeps the relaxed constraint strictly feasible at the start.
RECOVERY_ACCEL = 1.0
RECOVERY_MIN_TIME = 0.3
RECOVERY_EPS = 1e-4
#: Dead time [s] before the relaxation starts to shrink: an underactuated vehicle must first turn
#: its thrust (a quadrotor tilts in about 0.1 s) before it can accelerate out of the violated set.
#: Granted only at the first tick of a violation episode: were it granted again at every tick,
#: the vehicle could coast on into the obstacle for ever (each plan promising to leave later).
RECOVERY_DEAD_TIME = 0.1
#: Deceleration [m/s^2] assumed to stop an inward velocity (the braking room v_in^2 / (2 a)).
RECOVERY_BRAKE_ACCEL = 3.0


def relaxation_profile(x0, obstacles, N: int, dt: float, dead_time: float = RECOVERY_DEAD_TIME) -> np.ndarray:
    """(n_obstacles, 4): violation v0, amplitude amp, duration T [s] and dead time t_d [s] of the
    infeasible-start relaxation of each obstacle (all 0 where the start does not violate it).
    See ``start_relaxation``."""
    x0 = np.asarray(x0, float)
    p0 = x0[:3]
    out = np.zeros((len(obstacles), 4))
    v_W = None  # world velocity, computed at the first violated obstacle (usually none is)
    for j, o in enumerate(obstacles):
        v0 = -(float(o.signed_distance(p0)) - o.margin)
        if v0 <= 0.0:
            continue
        if v_W is None:
            if x0.shape[0] >= 10:
                v_W = quat_to_rot(x0[3:7] / np.linalg.norm(x0[3:7])) @ x0[7:10]
            else:
                v_W = np.zeros(3)
        n = p0 - np.asarray(o.center, float)
        if o.kind == "cylinder":
            n[2] = 0.0
        nn = np.linalg.norm(n)
        v_in = max(0.0, -float(n @ v_W) / nn) if nn > 1e-12 else float(np.linalg.norm(v_W))
        amp = v0 + v_in * dead_time + v_in ** 2 / (2.0 * RECOVERY_BRAKE_ACCEL) + RECOVERY_EPS
        T = np.sqrt(6.0 * amp / RECOVERY_ACCEL) + 2.0 * v_in / RECOVERY_ACCEL
        T_max = max(RECOVERY_MIN_TIME, (N - 1) * dt - dead_time)  # out before the last segment starts
        out[j] = (v0, amp, float(np.clip(T, RECOVERY_MIN_TIME, T_max)), dead_time)
    return out


def obstacle_columns(obstacles):
    """(centers (n, 3), radii (n,), margins (n,), is_cylinder (n,) as 0 / 1) of ``obstacles``, the
    arguments of ``no_start_violation``."""
    n = len(obstacles)
    C, R, M, cyl = np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n)
    for j, o in enumerate(obstacles):
        C[j], R[j], M[j], cyl[j] = o.center, o.radius, o.margin, 1.0 if o.kind == "cylinder" else 0.0
    return C, R, M, cyl


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def no_start_violation(x0, C, R, M, cyl):
    """True when the start state x0 violates no obstacle, i.e. every violation v0 of
    ``relaxation_profile`` is <= 0, in one compiled pass (the MPC's test at every tick): v0 =
    -((|p0 - c| - r) - margin) with the norm of ``ObstacleConstraint.signed_distance``
    (``np.linalg.norm``: the square root of the sequential sum of squares; a cylinder's over x, y),
    so the same numbers and decision (``tests/test_ocp_factory.py``)."""
    for j in range(C.shape[0]):
        d0 = x0[0] - C[j, 0]
        d1 = x0[1] - C[j, 1]
        ss = d0 * d0 + d1 * d1
        if cyl[j] == 0.0:
            d2 = x0[2] - C[j, 2]
            ss = ss + d2 * d2
        v0 = -((math.sqrt(ss) - R[j]) - M[j])
        if not v0 <= 0.0:
            return False
    return True


def relaxation_from_profile(profile: np.ndarray, t_since_anchor: float, N: int, dt: float,
                            intersample: bool) -> np.ndarray:
    """(N, n_obstacles) relaxation of the stages of a horizon that starts ``t_since_anchor`` [s]
    after the profile (``relaxation_profile``) was anchored."""
    profile = np.asarray(profile, float).reshape(-1, 4)
    t = t_since_anchor + dt * (np.arange(N) + (0.0 if intersample else 1.0))  # segment start / knot
    relax = np.zeros((N, profile.shape[0]))
    for j, (_, amp, T, td) in enumerate(profile):
        if amp > 0.0:
            tau = np.clip((t - td) / T, 0.0, 1.0)
            # max(0, .): the smoothstep is >= 0, but rounds to -1e-19 at tau = 1
            relax[:, j] = np.maximum(amp * (1.0 - 3.0 * tau ** 2 + 2.0 * tau ** 3), 0.0)
    return relax


def start_relaxation(x0, obstacles, N: int, dt: float, intersample: bool,
                     dead_time: float = RECOVERY_DEAD_TIME) -> np.ndarray:
    """(N, n_obstacles) [m] amounts subtracted from the obstacle radii when the start state
    already violates them, so that the problem from an infeasible start is feasible and its plan
    leaves the violated set.

    For an obstacle violated by v0 = r + margin - dist(p0) > 0, approached at the outward-normal
    speed -v_in (v_in > 0 moving inward), the vehicle goes on inward for the dead time t_d
    (``dead_time``: ``RECOVERY_DEAD_TIME`` at the first violated tick, 0 afterwards; the MPC
    tracks this) and then needs the braking distance v_in^2 / (2 a_b), a_b =
    ``RECOVERY_BRAKE_ACCEL``: b = v_in t_d + v_in^2 / (2 a_b). The constraint
    at time t is relaxed by (v0 + b + eps) s((t - t_d) / T) with the smoothstep
    s(tau) = 1 - 3 tau^2 + 2 tau^3 (1 for tau <= 0, 0 for tau >= 1): the allowed violation shrinks
    monotonically from the start's own (plus the braking room) to zero at t_d + T, with zero rate
    at both ends. s has a peak second derivative of 6 / T^2, so T = sqrt(6 (v0 + b + eps) / a_rec)
    + 2 v_in / a_rec asks for an outward acceleration of about a_rec after the braking; T is kept
    within [``RECOVERY_MIN_TIME``, (N - 1) dt - t_d], so that the plan is out of the violated set
    before its last segment. Measured on 200 random starts inside the margin of, or
    inside, random spheres and pillars (``tests/test_safety.py``): with a_rec = 2 m/s^2 and no dead
    time 21 % of the cold solves failed (the plan cannot tilt fast enough); with these values
    fewer than 1 %. Constraints not violated at the start are not relaxed.

    In the closed loop the profile is anchored in time at the first violated tick (``core.control.mpc``
    keeps (amp, T, t_d, anchor time) in its warm start, in the Context) and only re-anchored, with
    no dead time, when the vehicle is found outside it: recomputing it from scratch at every tick
    would let each plan promise to brake later, and the vehicle coast on into the obstacle
    (measured in scenario 3 before the anchoring: vanilla MPC 4.8 mm deep instead of 0.7 mm).
    """
    return relaxation_from_profile(relaxation_profile(x0, obstacles, N, dt, dead_time), 0.0, N, dt, intersample)


def obstacle_array(obstacles) -> np.ndarray:
    """Pack obstacles into (n, 6): cx, cy, cz, r + margin, is_cylinder, 0."""
    out = np.zeros((len(obstacles), 6))
    for i, o in enumerate(obstacles):
        out[i, :3] = o.center
        out[i, 3] = o.radius + o.margin
        out[i, 4] = 1.0 if o.kind == "cylinder" else 0.0
    return out


@dataclass(frozen=True)
class QuadrotorCostWeights:
    """Weights of the tracking cost (every controller reads them from one instance).

    Running cost per knot (times dt)::

        (p - p_ref)^T Wp (p - p_ref) + (R v_B - v_ref)^T Wv (R v_B - v_ref)
        + w_B^T Ww w_B + att^T Watt att + (u - u_ref)^T Wu (u - u_ref),   att = Log(q)

    terminal: the p and v terms with WpN, WvN. Diagonals given as 3- or 4-vectors.
    """

    Wp: tuple = (10.0, 10.0, 10.0)
    Wv: tuple = (1.0, 1.0, 1.0)
    Ww: tuple = (0.1, 0.1, 0.1)
    Watt: tuple = (0.0, 0.0, 0.0)
    Wu: tuple = (0.01, 0.01, 0.01, 0.01)
    WpN: tuple = (100.0, 100.0, 100.0)
    WvN: tuple = (10.0, 10.0, 10.0)

    def __post_init__(self):
        for name in ("Wp", "Wv", "Ww", "Watt", "Wu", "WpN", "WvN"):
            v = np.asarray(getattr(self, name), float)
            n = 4 if name == "Wu" else 3
            if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"cost weight {name} must be {n} finite numbers >= 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, tuple(v.tolist()))

    def packed(self) -> np.ndarray:
        """(7, 4) array: rows Wp, Wv, Ww, Watt, Wu, WpN, WvN (3-vectors zero padded)."""
        W = np.zeros((7, 4))
        for i, name in enumerate(("Wp", "Wv", "Ww", "Watt", "Wu", "WpN", "WvN")):
            v = getattr(self, name)
            W[i, : len(v)] = v
        return W


# The benchmark OCP of benchmarks/problems.py (and the default MPC cost).
BENCHMARK_WEIGHTS = QuadrotorCostWeights()
#: The default vehicle, built once: ``QuadrotorParams`` is frozen, and validating it (a rank test
#: of the allocation matrix) cost more than a warm solve when every problem built its own.
DEFAULT_PARAMS = QuadrotorParams()


@dataclass
class OcpResult:
    """What ``IpddpSolver.solve`` returns. Arrays are owned by the result."""

    status: str  # "converged" | "iteration_cap" | "time_cap" | "failed"
    X: np.ndarray  # (N+1, nx)
    U: np.ndarray  # (N, nu)
    s: np.ndarray  # (N, nc) duals
    y: np.ndarray  # (N, nc) slacks
    mu: float  # barrier parameter at exit
    cost: float
    max_violation: float  # max(0, max c) over the returned trajectory
    iterations: int
    kkt_error: float
    solve_time_s: float
    message: str = ""
    K: np.ndarray | None = None  # (N, nu, ndx) gains of the last optimality test (core.solver.ipddp E7): the last backward pass's (at the returned iterate only with IpddpOptions.final_gains), else the warm start's, or None
    initial_violation: float = float("nan")  # max(0, max c) of the initial guess's rollout

    @property
    def converged(self) -> bool:
        return self.status == "converged"


@dataclass
class QuadrotorOcp:
    """The quadrotor MPC problem (Problem 1 / Problem 2 of the paper, discretised).

    ``d_W`` (6,) is the world-frame wrench held constant over the horizon: zero for vanilla MPC,
    the NDOB estimate (rotated to the world frame at the OCP's start) for DA-MPC (eq. 37b).
    References: p_ref (N+1, 3), v_ref (N+1, 3) world frame; u_ref (N, 4); q_ref (N+1, 4) or None,
    the reference attitude (unit quaternions (w, x, y, z); a yaw-rotated hover from
    ``core.profiles.WaypointReference``): the attitude term of the cost becomes
    att = Log(q_ref^-1 q) instead of Log(q) (``QuadrotorCostWeights``; with Watt = 0, the
    default, it has no effect). None: the paper's cost, computed as before.
    """

    x0: np.ndarray
    p_ref: np.ndarray
    N: int = 20
    dt: float = 0.05
    params: QuadrotorParams = field(default_factory=lambda: DEFAULT_PARAMS)  # frozen: one shared default
    weights: QuadrotorCostWeights = BENCHMARK_WEIGHTS
    v_ref: np.ndarray | None = None
    u_ref: np.ndarray | None = None
    d_W: np.ndarray | None = None
    obstacles: tuple = ()
    intersample: bool = False  # obstacle constraints between knots (module docstring)
    intersample_method: str = INTERSAMPLE_METHOD  # "segment" | "midpoint" (used when intersample)
    recover: bool = True  # relax constraints the start state violates (``start_relaxation``)
    relax: np.ndarray | None = None  # (N, n_obstacles) [m] given relaxation; None: ``start_relaxation``
    d_B: np.ndarray | None = None  # (6,) body-frame wrench held over the horizon (eq. 37b); None = 0
    q_ref: np.ndarray | None = None  # (N+1, 4) or (4,) reference attitude; None: Log(q) in the cost

    nx = 13
    ndx = 12
    nu = 4

    def __post_init__(self):
        # (built once per MPC tick: the defaults take paths without numpy calls where they can)
        if not (isinstance(self.N, (int, np.integer)) and self.N >= 1):
            raise ValueError(f"N must be a positive integer, got {self.N!r}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be > 0 [s], got {self.dt!r}")
        x0 = np.array(self.x0, float)  # a copy
        if x0.shape != (13,):
            raise ValueError(f"x0 must have shape (13,), got {x0.shape}")
        if not np.isfinite(x0).all():
            raise ValueError(f"x0 must be finite, got {x0}")
        q = x0[3:7]
        # the sum of squares in index order, each product rounded (as ``_tick_data_ok`` computes it):
        # numpy's ``q.dot(q)`` is BLAS's ddot, whose rounding depends on the CPU's kernel (on an
        # AVX-512 host it differs in 12 % of random quaternions), so it would tie the problem to the host
        q0, q1, q2, q3 = q.tolist()
        nq = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        if not 0.5 < nq < 2.0:
            raise ValueError(f"x0 quaternion must be (near) unit norm, got norm {nq:.6g}")
        q /= nq
        self.x0 = x0
        self.p_ref = self._traj("p_ref", self.p_ref, self.N + 1, 3)
        self.v_ref = np.zeros((self.N + 1, 3)) if self.v_ref is None else self._traj("v_ref", self.v_ref, self.N + 1, 3)
        uh = self.params.hover_thrust
        if self.u_ref is None and math.isfinite(uh):
            self.u_ref = np.empty((self.N, 4))
            self.u_ref.fill(uh)
        else:
            self.u_ref = self._traj("u_ref", np.full(4, uh) if self.u_ref is None else self.u_ref, self.N, 4)
        if self.q_ref is not None:
            self.q_ref = self._unit_quaternions(self.q_ref, self.N)
        self.d_W = self._wrench("d_W", self.d_W)
        self.d_B = self._wrench("d_B", self.d_B)
        self.obstacles = tuple(self.obstacles)
        for o in self.obstacles:
            if not isinstance(o, ObstacleConstraint):
                raise ValueError(f"obstacles must be ObstacleConstraint, got {o!r}")
        self.intersample = bool(self.intersample)
        if self.intersample_method not in ("segment", "midpoint"):
            raise ValueError(f"intersample_method must be 'segment' or 'midpoint', got {self.intersample_method!r}")
        if not self.recover or not self.obstacles:
            self.relax = np.zeros((self.N, len(self.obstacles)))
        elif self.relax is None:
            self.relax = start_relaxation(self.x0, self.obstacles, self.N, self.dt, self.intersample)
        else:
            self.relax = np.ascontiguousarray(self.relax, dtype=float)
            if self.relax.shape != (self.N, len(self.obstacles)) or not np.isfinite(self.relax).all() \
                    or (self.relax < 0).any():
                raise ValueError(f"relax must be ({self.N}, {len(self.obstacles)}) finite numbers >= 0")

    @classmethod
    def _unit_quaternions(cls, q_ref, N):
        """q_ref (4,) or (N+1, 4), unit quaternions to 1e-6, renormalised: (N+1, 4)."""
        q = cls._traj("q_ref", q_ref, N + 1, 4)
        nq = np.linalg.norm(q, axis=1)
        if np.any(np.abs(nq - 1.0) > 1e-6):
            raise ValueError(f"q_ref must hold unit quaternions, got norms {nq.min():.6g}..{nq.max():.6g}")
        return np.ascontiguousarray(q / nq[:, None])

    @staticmethod
    def _wrench(name, value):
        """A held wrench (6,): zeros for None, else 6 finite numbers (ValueError naming ``name``)."""
        if value is None:
            return np.zeros(6)
        d = np.asarray(value, float)
        if d.shape != (6,) or not np.isfinite(d).all():
            raise ValueError(f"{name} must be 6 finite numbers, got {value!r}")
        return d

    @staticmethod
    def _traj(name, value, n, m):
        a = np.asarray(value, float)
        if a.shape == (m,):
            if not np.isfinite(a).all():
                raise ValueError(f"{name} must be finite")
            out = np.empty((n, m))
            out[:] = a
            return out
        if a.shape != (n, m):
            raise ValueError(f"{name} must have shape ({m},) or ({n}, {m}), got {a.shape}")
        a = np.ascontiguousarray(a)
        if not _kern.all_finite(a):  # one compiled pass (built at every MPC tick)
            raise ValueError(f"{name} must be finite")
        return a

    @property
    def n_box(self) -> int:
        return 2 * self.nu

    @property
    def chord_code(self) -> int:
        """Kernel code of the obstacle rows (``INTERSAMPLE_MODES``)."""
        return INTERSAMPLE_MODES[self.intersample_method] if self.intersample else 0

    @property
    def nc(self) -> int:
        return 2 * self.nu + len(self.obstacles) * (2 if self.chord_code == 2 else 1)

    def model(self) -> QuadrotorModel:
        return QuadrotorModel(self.params)

    def hover_guess(self) -> np.ndarray:
        return np.full((self.N, 4), self.params.hover_thrust)

    # ---------------- reference (plain numpy) evaluation -----------------
    def stage_cost(self, k, x, u) -> float:
        W = self.weights
        R = quat_to_rot(x[3:7])
        ep = x[:3] - self.p_ref[k]
        ev = R @ x[7:10] - self.v_ref[k]
        att = quat_log(x[3:7] if self.q_ref is None else quat_mul(quat_conj(self.q_ref[k]), x[3:7]))
        eu = u - self.u_ref[k]
        return self.dt * (ep @ (np.array(W.Wp) * ep) + ev @ (np.array(W.Wv) * ev)
                          + x[10:] @ (np.array(W.Ww) * x[10:]) + att @ (np.array(W.Watt) * att)
                          + eu @ (np.array(W.Wu) * eu))

    def terminal_cost(self, x) -> float:
        W = self.weights
        R = quat_to_rot(x[3:7])
        ep = x[:3] - self.p_ref[self.N]
        ev = R @ x[7:10] - self.v_ref[self.N]
        return ep @ (np.array(W.WpN) * ep) + ev @ (np.array(W.WvN) * ev)

    def total_cost(self, X, U) -> float:
        return float(sum(self.stage_cost(k, X[k], U[k]) for k in range(self.N)) + self.terminal_cost(X[self.N]))

    def reference_rollout(self, U) -> np.ndarray:
        """Rollout through ``QuadrotorModel`` (input checks; equal to ``rollout`` to round-off)."""
        return self.model().rollout(self.x0, U, self.dt, d_W=self.d_W, d_B=self.d_B)

    # ---------------- core.solver.ocp_model.OcpModel (compiled kernels, core.solver.quadrotor_eval) ----------
    #: the ``OcpModel`` methods delegated to the compiled evaluation (``_kernels``)
    _DELEGATED = ("rollout", "cost", "constraints", "derivatives", "optimality", "forward")

    def _kernels(self):
        """The compiled evaluation (``core.solver.quadrotor_eval.QuadrotorKernels``), built on first
        use; its methods ``_DELEGATED`` are then also bound on this instance (they shadow the
        class's delegating methods, so the solver's calls go straight to the kernels, without two
        Python frames each: about 10 of them per MPC solve)."""
        f = self.__dict__
        k = f.get("_kernel_cache")
        if k is None:
            proto = f.get("_kernel_proto")  # a QuadrotorOcpFactory's problem (its docstring)
            if proto is not None:
                k = proto.for_problem(self)
            else:
                from .quadrotor_eval import QuadrotorKernels

                k = QuadrotorKernels(self)
            f["_kernel_cache"] = k
            for name in self._DELEGATED:
                f[name] = getattr(k, name)
        return k

    def release(self, recycle: bool = False) -> None:
        """Drop the cached compiled evaluation (``_kernels``) and its bound methods. The kernels
        refer to their problem, so the two form a reference cycle that only Python's cyclic
        garbage collector frees; the MPC calls this when its tick is done with the problem, so
        that the problem, its kernels and their scratch buffers are freed at once, not at the
        collector's next pass. A later evaluation builds the kernels again.

        ``recycle`` (a ``QuadrotorOcpFactory`` problem only): hand the kernels and their scratch
        buffers back to the factory, whose next problem reuses them
        (``QuadrotorKernels.recycle``). Only for a caller that keeps nothing the problem's
        evaluations returned that lives in those buffers: the ``Derivatives`` arrays (the
        solver's ``OcpResult`` holds none of them; ``core.control.mpc.MpcController.step``)."""
        f = self.__dict__
        k = f.pop("_kernel_cache", None)
        for name in self._DELEGATED:
            f.pop(name, None)
        if recycle and k is not None:
            proto = f.get("_kernel_proto")
            if proto is not None:
                proto.recycle(k)

    def input_bounds(self):
        """(u_lo, u_hi), (4,) each: a new pair, or for a ``QuadrotorOcpFactory`` problem the
        factory's pair, shared and read-only by convention (the solver reads them at every solve,
        ``core.solver.ipddp``; so do ``core.solver.warmstart.feedback_rollout`` and ``warmup.py``)."""
        b = self.__dict__.get("_bounds")
        if b is not None:
            return b
        lo, hi = np.empty(4), np.empty(4)  # (np.full costs a few times more; read once per solve)
        lo.fill(self.params.u_min)
        hi.fill(self.params.u_max)
        return lo, hi

    def initial_guess(self) -> np.ndarray:
        return self.hover_guess()

    @staticmethod
    def integrate(x, dx) -> np.ndarray:
        return state_integrate(np.asarray(x, float), np.asarray(dx, float))

    @staticmethod
    def difference(x0, x1) -> np.ndarray:
        return state_difference(np.asarray(x0, float), np.asarray(x1, float))

    def step(self, x, u) -> np.ndarray:
        return self._kernels().step(x, u)

    def step_jacobians(self, x, u):
        return self._kernels().step_jacobians(x, u)

    def rollout(self, U) -> np.ndarray:
        return self._kernels().rollout(U)

    def cost(self, X, U) -> float:
        return self._kernels().cost(X, U)

    def constraints(self, X, U) -> np.ndarray:
        return self._kernels().constraints(X, U)

    def derivatives(self, X, U):
        return self._kernels().derivatives(X, U)

    def optimality(self, X, U, s, y, mu, K):
        """The optional ``OcpModel.optimality`` (E7 of ``core.solver.ipddp`` without the
        linearisation; ``core.solver.quadrotor_eval.QuadrotorKernels.optimality``)."""
        return self._kernels().optimality(X, U, s, y, mu, K)

    def forward(self, X, U, s, y, gains, alpha):
        return self._kernels().forward(X, U, s, y, gains, alpha)

    def constraint_values(self, X, U) -> np.ndarray:
        """c (N, nc): box rows [u - u_hi, u_lo - u], then one row per obstacle on x_{k+1}."""
        P = self.params
        c = np.empty((self.N, self.nc))
        c[:, :4] = U - P.u_max
        c[:, 4:8] = P.u_min - U
        nob = len(self.obstacles)
        for j, o in enumerate(self.obstacles):
            if self.chord_code == 1:
                dist = segment_distance(X[:-1, :3], X[1:, :3], o.center, o.kind == "cylinder") - o.radius
            else:
                dist = o.signed_distance(X[1:, :3])
            c[:, 8 + j] = -(dist - o.margin) - self.relax[:, j]
            if self.chord_code == 2:
                mid = o.signed_distance(0.5 * (X[:-1, :3] + X[1:, :3]))
                c[:, 8 + nob + j] = -(mid - o.margin) - self.relax[:, j]
        return c

    def max_violation(self, X, U) -> float:
        return float(max(0.0, np.max(self.constraint_values(X, U))))


@njit(cache=True, no_cfunc_wrapper=True, fastmath=False)
def _tick_data_ok(x, p, v, d):
    """``QuadrotorOcpFactory.build``'s one compiled pass over a tick's arrays: x (13,) (a copy of
    the start state), p and v (n, 3) and d (6,) all finite and the quaternion x[3:7] of norm in
    (0.5, 2); then x[3:7] is normalised in place as ``QuadrotorOcp.__post_init__`` does it (the
    norm as the square root of the sum of squares in index order, each product rounded; then one
    division per entry; ``tests/test_ocp_factory.py``). Returns False (x unchanged)
    when a check fails."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    for i in range(d.shape[0]):
        if not np.isfinite(d[i]):
            return False
    for k in range(p.shape[0]):
        for j in range(3):
            if not (np.isfinite(p[k, j]) and np.isfinite(v[k, j])):
                return False
    nq = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
    if not 0.5 < nq < 2.0:
        return False
    for i in range(3, 7):
        x[i] = x[i] / nq
    return True


class QuadrotorOcpFactory:
    """``QuadrotorOcp`` problems of one controller: the same horizon, vehicle, weights, obstacles and
    between-knots method, different start states, references, held wrenches and relaxations (the
    MPC builds one per tick, ``core.control.mpc.MpcController.build_ocp``).

    The static fields are validated once, here, by building a prototype with the full
    ``QuadrotorOcp.__post_init__``; ``build`` then checks only the per-tick arrays (shapes, and
    finiteness in one compiled pass, ``_tick_data_ok``, which also normalises the start quaternion
    with the same arithmetic as ``__post_init__``) and fills the instance's fields directly, so a
    problem from ``build`` has the same field values, bit for bit, as ``QuadrotorOcp(...)`` with
    the same arguments (``tests/test_ocp_factory.py``). Anything ``build`` does not accept as is
    (a bad shape, a non-finite entry, a start quaternion of norm outside (0.5, 2), both held
    wrenches, a relaxation other than the factory's zeros) goes through ``QuadrotorOcp(...)``,
    which validates it (and raises its usual ``ValueError``).

    Shared constants (never written: the kernels and the solver only read problem data): the
    default input reference ``u_ref``, the zero velocity reference, the zero held wrench, the
    zero relaxation ``zero_relax``, the input bounds (``QuadrotorOcp.input_bounds``) and the
    packed kernel data (``core.solver.quadrotor_eval``, ``QuadrotorKernels.for_problem``); every
    other array of a problem is its own. The factory carries nothing from tick to tick: the
    kernels a problem hands back (``QuadrotorOcp.release(recycle=True)``) are scratch, every
    buffer written before it is read.
    """

    def __init__(self, N: int, dt: float, params: QuadrotorParams, weights: QuadrotorCostWeights,
                 obstacles: tuple = (), intersample: bool = False, intersample_method: str = INTERSAMPLE_METHOD):
        nob = len(tuple(obstacles))
        proto = QuadrotorOcp(x0=np.array([0.0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0]), p_ref=np.zeros(3), N=N, dt=dt,
                             params=params, weights=weights, obstacles=obstacles, intersample=intersample,
                             intersample_method=intersample_method, relax=np.zeros((N, nob)) if nob else None)
        self.N = proto.N
        self._n = proto.N + 1
        self.nc = proto.nc
        self.zero_relax = proto.relax  # (N, n_obstacles) zeros: no constraint is relaxed
        self._zeros_v = np.zeros((proto.N + 1, 3))
        self._zero_d = np.zeros(6)
        self._static = dict(N=proto.N, dt=proto.dt, params=proto.params, weights=proto.weights, u_ref=proto.u_ref,
                            obstacles=proto.obstacles, intersample=proto.intersample,
                            intersample_method=proto.intersample_method, recover=True, q_ref=None)
        # QuadrotorOcp.input_bounds of every problem: constants, read-only by convention (left
        # writeable: a read-only array would give the solver's compiled callees another specialisation)
        self._static["_bounds"] = proto.input_bounds()
        from .quadrotor_eval import QuadrotorKernels

        self._static["_kernel_proto"] = QuadrotorKernels(proto)

    def build(self, x0, p_ref, v_ref=None, d_W=None, d_B=None, q_ref=None, relax=None) -> QuadrotorOcp:
        """The problem ``QuadrotorOcp(x0=x0, p_ref=p_ref, v_ref=v_ref, d_W=d_W, d_B=d_B, q_ref=q_ref,
        relax=relax, <the factory's static fields>)``; ``relax`` None or ``zero_relax``: no
        relaxation. p_ref / v_ref (N+1, 3); v_ref None: zeros."""
        S = self._static
        n = self._n
        x = np.array(x0, float)  # a copy (normalised in place by _tick_data_ok)
        p = np.ascontiguousarray(p_ref, dtype=float)
        v = self._zeros_v if v_ref is None else np.ascontiguousarray(v_ref, dtype=float)
        d = self._zero_d if d_B is None else d_B
        if d_W is not None:
            d = d_W
        fast = (x.shape == (13,) and p.shape == (n, 3) and v.shape == (n, 3) and (d_W is None or d_B is None)
                and (relax is None or relax is self.zero_relax))
        if fast:
            d = np.asarray(d, dtype=float)
            fast = d.shape == (6,) and d.flags.c_contiguous and _tick_data_ok(x, p, v, d)
        if not fast:
            return QuadrotorOcp(x0=x0, p_ref=p_ref, v_ref=v_ref, d_W=d_W, d_B=d_B, q_ref=q_ref,
                                relax=self.zero_relax if relax is None else relax, **{
                                    k: S[k] for k in ("N", "dt", "params", "weights", "obstacles", "intersample",
                                                      "intersample_method")})
        ocp = object.__new__(QuadrotorOcp)
        f = ocp.__dict__
        f.update(S)
        f["x0"], f["p_ref"], f["v_ref"] = x, p, v
        zd = self._zero_d
        f["d_W"] = zd if d_W is None else d
        f["d_B"] = zd if d_B is None else d
        f["relax"] = self.zero_relax
        if q_ref is not None:
            f["q_ref"] = QuadrotorOcp._unit_quaternions(q_ref, S["N"])
        return ocp
