"""The solver benchmark problems B1-B4, defined once (``benchmarks/solver.py`` and
``tests/test_ipddp.py`` both import them).

All are the quadrotor OCP of ``dampc_drake/core/solver/ocp.py`` (``QuadrotorOcp``: N = 20 knots of
dt = 0.05 s, RK4, the benchmark cost, inputs boxed in [u_min, u_max]):

* ``B1``: from hover at (1, 0, 1) to p_ref = (0, 0, 0.5), hover-thrust guess;
* ``B2``: B1 plus the sphere ``SPHERE`` (c = (0.5, 0, 0.75), r = 0.2) at knots 1..N, hover guess
  (feasible); ``B2-cross``: the same from ``crossing_guess()`` (B1's optimum, whose rollout goes
  through the sphere: an infeasible start);
* ``B3``: recover from a 30 deg roll and w_B = (1, -1, 0.5) rad/s at (0, 0, 1), p_ref = (0, 0, 1);
* ``B4``: 2 s receding horizon (``MPC_STEPS`` solves at 100 Hz, the first input held ``MPC_DT``
  and integrated in ``MPC_SUBSTEPS`` RK4 steps) on the nominal model, warm started; ``B4-obs``
  with B2's sphere; ``B4-obs-seg`` with the sphere also imposed between the knots
  (``intersample``, the MPC's default in ``dampc_drake/core/control/mpc.py``).

``IPOPT_COST`` holds the optima CasADi + IPOPT (exact Hessian, multiple shooting, the same RK4
step) reaches on the cold problems; B2 has two local optima, under and over the sphere (``side``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dampc_drake.core.model.lie import quat_exp
from dampc_drake.core.model.params import hover_state
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorOcp

N, DT = 20, 0.05  # knots and knot spacing of every problem [s]
SPHERE = ObstacleConstraint("sphere", (0.5, 0.0, 0.75), 0.2)
MPC_DT = 0.01  # s between MPC solves (100 Hz)
MPC_SUBSTEPS = 10  # RK4 substeps of the plant per MPC period
MPC_STEPS = 200  # 2 s
P_REF_B1 = (0.0, 0.0, 0.5)

# IPOPT's optima (cost of its inputs re-simulated with our RK4), the reference of the cold problems.
IPOPT_COST = {"B1": 7.843673, "B2-under": 8.102452, "B2-over": 8.606782, "B3": 0.532543}


@dataclass(frozen=True)
class Instance:
    """One benchmark problem: start state, reference, obstacles, guess, and whether it is a
    receding-horizon (MPC) problem."""

    name: str
    x0: np.ndarray
    p_ref: tuple
    obstacles: tuple = ()
    guess: str = "hover"  # "hover" | "cross"
    mpc: bool = False
    intersample: bool = False  # obstacle constraints on the segments between knots

    def ocp(self, x0=None, **overrides) -> QuadrotorOcp:
        """The problem's OCP, from ``x0`` (default: the problem's start state); ``overrides`` replace
        or add ``QuadrotorOcp`` fields (a variant: other ``obstacles``, ``recover=False``, ...)."""
        kw = {"x0": self.x0 if x0 is None else x0, "p_ref": np.array(self.p_ref, float), "N": N, "dt": DT,
              "obstacles": self.obstacles, "intersample": self.intersample}
        kw.update(overrides)
        return QuadrotorOcp(**kw)


def b1_start_state() -> np.ndarray:
    """Hover at (1, 0, 1): the start of B1, B2 and B4."""
    return hover_state((1.0, 0.0, 1.0))


def b3_start_state() -> np.ndarray:
    """Hover at (0, 0, 1) rolled by 30 deg about x_B, spinning at w_B = (1, -1, 0.5) rad/s."""
    x = hover_state((0.0, 0.0, 1.0))
    x[3:7] = quat_exp(np.array([np.deg2rad(30.0), 0.0, 0.0]))
    x[10:13] = (1.0, -1.0, 0.5)
    return x


INSTANCES = (
    Instance("B1", b1_start_state(), P_REF_B1),
    Instance("B2", b1_start_state(), P_REF_B1, (SPHERE,)),
    Instance("B2-cross", b1_start_state(), P_REF_B1, (SPHERE,), guess="cross"),
    Instance("B3", b3_start_state(), (0.0, 0.0, 1.0)),
    Instance("B4", b1_start_state(), P_REF_B1, mpc=True),
    Instance("B4-obs", b1_start_state(), P_REF_B1, (SPHERE,), mpc=True),
    Instance("B4-obs-seg", b1_start_state(), P_REF_B1, (SPHERE,), mpc=True, intersample=True),
)
PROBLEMS = {inst.name: inst for inst in INSTANCES}


def problem(name: str) -> Instance:
    """The problem called ``name`` (``B1`` ... ``B4-obs-seg``)."""
    try:
        return PROBLEMS[name]
    except KeyError:
        raise KeyError(f"no benchmark problem {name!r}; known: {', '.join(PROBLEMS)}") from None


_CROSS_GUESS = None


def crossing_guess() -> np.ndarray:
    """Inputs whose rollout from B1's x0 goes through the sphere: B1's optimum from the hover guess
    (IP-DDP at tol 1e-7; the path from (1, 0, 1) to (0, 0, 0.5) passes the sphere's centre).
    Computed once per process; a copy is returned."""
    global _CROSS_GUESS
    if _CROSS_GUESS is None:
        from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver

        b1 = PROBLEMS["B1"].ocp()
        U = IpddpSolver(IpddpOptions(tol=1e-7)).solve(b1).U.copy()
        dmin = SPHERE.signed_distance(b1.rollout(U)[1:, :3]).min()
        if not dmin < 0:
            raise RuntimeError(f"crossing guess does not enter the sphere (min distance {dmin})")
        _CROSS_GUESS = U
    return _CROSS_GUESS.copy()


def initial_guess(inst: Instance) -> np.ndarray:
    """The problem's initial input guess (N, 4): hover thrust, or ``crossing_guess()``."""
    if inst.guess == "cross":
        return crossing_guess()
    return inst.ocp().hover_guess()


def side(X: np.ndarray) -> str:
    """'over' / 'under' the sphere: z where the trajectory crosses x = 0.5 vs the centre's 0.75
    ('none' if it never crosses)."""
    cx, cz = SPHERE.center[0], SPHERE.center[2]
    for k in range(len(X) - 1):
        a, b = X[k, 0] - cx, X[k + 1, 0] - cx
        if a == 0 or a * b < 0 or b == 0:
            t = 0.0 if a == b else a / (a - b)
            z = X[k, 2] + t * (X[k + 1, 2] - X[k, 2])
            return "over" if z > cz else "under"
    return "none"


def ipopt_cost(name: str, X: np.ndarray | None = None) -> float:
    """IPOPT's optimum of cold problem ``name``; for B2 / B2-cross the one on the side of ``X``."""
    if name.startswith("B2"):
        return IPOPT_COST[f"B2-{side(X)}"]
    return IPOPT_COST[name]


def score(inst: Instance, U: np.ndarray, x0=None) -> dict:
    """Cost and violation of the inputs U under OUR RK4 and the shared benchmark cost (never a
    solver's own figure); for obstacle problems also the side and the knots' clearance."""
    ocp = inst.ocp(x0)
    U = np.asarray(U, float)
    X = ocp.rollout(U)
    out = {"cost": ocp.total_cost(X, U), "max_violation": ocp.max_violation(X, U)}
    if inst.obstacles:
        out["side"] = side(X)
        out["min_clearance_m"] = float(SPHERE.signed_distance(X[1:, :3]).min())
    return out
