"""The model interface of the IP-DDP solver (``core.solver.ipddp``): the one thing the solver depends on.

An optimal control problem is handed to ``IpddpSolver.solve`` as any object that satisfies
``OcpModel`` (a ``typing.Protocol``: structural, no base class needed). The solver never asks what
type it was given. Implementations in this package:

* ``core.solver.ocp.QuadrotorOcp``: the quadrotor of eq. 46 (numba kernels, the fast path);
* ``core.solver.generic_ocp.ManifoldOcp``: any robot given as a continuous model ``core.model.generic_model``
  (e.g. a Drake MultibodyPlant through ``dampc_drake.models.mbp_model``), numba RK4;
* ``core.solver.ipddp_reference.GenericOcp``: a Euclidean OCP of numpy callables (tests, LQ problems).

Shapes (N knots, nx raw state size, ndx tangent size, nu inputs, nc constraints per stage)::

    x (nx,)  dx (ndx,)  X (N+1, nx)  U (N, nu)
    A (N, ndx, ndx)  B (N, ndx, nu)                  discrete dynamics Jacobians (tangent space)
    lx (N, ndx)  lu (N, nu)  lxx (N, ndx, ndx)  luu (N, nu, nu)  lux (N, nu, ndx)   stage cost
    VxN (ndx,)  VxxN (ndx, ndx)                      terminal cost gradient / Gauss-Newton Hessian
    c (N, nc) <= 0  cx (N, nc, ndx)  cu (N, nc, nu)   stage constraints; rows [0, n_box) are the
                                                     input box (feasible interior-point variant)

State manifold (as Crocoddyl's ``StateAbstract``): ``integrate(x, dx)`` = x ⊕ dx and
``difference(x0, x1)`` = x1 ⊖ x0 (so that ``integrate(x0, difference(x0, x1)) == x1``); Jacobians
are taken with respect to dx at x (right perturbation, ``core.model.lie``).
"""
from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np


class Derivatives(NamedTuple):
    """First-order dynamics and constraints, Gauss-Newton cost derivatives along (X, U)
    (shapes in the module docstring)."""

    A: np.ndarray
    B: np.ndarray
    lx: np.ndarray
    lu: np.ndarray
    lxx: np.ndarray
    luu: np.ndarray
    lux: np.ndarray
    VxN: np.ndarray
    VxxN: np.ndarray
    c: np.ndarray
    cx: np.ndarray
    cu: np.ndarray


class Gains(NamedTuple):
    """Backward-pass result (E3, E4 of ``core.solver.ipddp``): feedforward / feedback of u, s and y.
    k (N, nu), K (N, nu, ndx), ks (N, nc), Ks (N, nc, ndx), ky (N, nc), Ky (N, nc, ndx)."""

    k: np.ndarray
    K: np.ndarray
    ks: np.ndarray
    Ks: np.ndarray
    ky: np.ndarray
    Ky: np.ndarray


@runtime_checkable
class OcpModel(Protocol):
    """What IP-DDP needs from a problem (module docstring for shapes)."""

    N: int  # knots
    nx: int  # raw state size
    ndx: int  # tangent size
    nu: int  # inputs
    nc: int  # constraint rows per stage
    n_box: int  # leading rows that are the input box (0 or 2 nu)
    x0: np.ndarray  # (nx,) fixed initial state

    # -- sizes and bounds
    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(u_lo (nu,), u_hi (nu,)); only read when ``n_box > 0``."""

    def initial_guess(self) -> np.ndarray:
        """(N, nu) default cold-start inputs (e.g. hover thrust, or zeros)."""

    # -- state manifold
    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """x ⊕ dx: (nx,), (ndx,) -> (nx,)."""

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        """x1 ⊖ x0: (nx,), (nx,) -> (ndx,)."""

    # -- dynamics
    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One discrete step over a knot interval: (nx,), (nu,) -> (nx,)."""

    def step_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(A (ndx, ndx), B (ndx, nu)) of ``step`` in tangent coordinates."""

    def rollout(self, U: np.ndarray) -> np.ndarray:
        """Open-loop rollout from ``x0``: U (N, nu) -> X (N+1, nx)."""

    # -- cost and constraints
    def cost(self, X: np.ndarray, U: np.ndarray) -> float:
        """Total cost: sum of stage costs plus the terminal cost."""

    def constraints(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """c (N, nc) (<= 0 is feasible)."""

    def derivatives(self, X: np.ndarray, U: np.ndarray) -> Derivatives:
        """Dynamics Jacobians, cost and constraint derivatives along (X, U)."""

    # -- the closed-loop rollout of the line search (E6 of core.solver.ipddp)
    def forward(self, X, U, s, y, gains: Gains, alpha: float):
        """u = U + alpha k + K (x̂ ⊖ x) (likewise s, y), x̂ rolled out from ``x0``.

        Returns (ok, Xn, Un, sn, yn, cn): ok False when the rollout is not finite; the box rows of
        ``yn`` are set to ``-cn`` (feasible variant). ``forward_reference`` is the readable
        version every model may use; a model may compile its own (the quadrotor does).
        """


# -- optional (the solver looks it up with ``getattr``; models without it behave as before)
#
#     def optimality(self, X, U, s, y, mu, K) -> tuple[float, np.ndarray]:
#         """(kkt, err (3,)): the optimality error E7 of ``core.solver.ipddp`` of the iterate
#         (X, U, s (N, nc), y (N, nc)) at barrier mu with gains K (N, nu, ndx) or None (K = 0),
#         equal up to round-off to ``ipddp_kernels.kkt_residual`` on ``derivatives(X, U)`` but
#         cheaper (no linearisation). The solver tries it for the check after a full step
#         ("Cheap optimality test" in ``core.solver.ipddp``). Implemented by
#         ``core.solver.ocp.QuadrotorOcp`` (``core.solver.quadrotor_eval.QuadrotorKernels.optimality``)."""
#
# It is not a Protocol member: ``isinstance(model, OcpModel)`` must keep holding for models without it.


def forward_reference(model: OcpModel, X, U, s, y, gains, alpha: float):
    """Readable forward pass (E6 of ``core.solver.ipddp``) through the Protocol's ``step`` and
    ``difference`` (the reference solver path, ``IpddpOptions.reference``). Same contract as
    ``OcpModel.forward``."""
    k, K, ks, Ks, ky, Ky = gains
    Xn = np.empty_like(X); Un = np.empty_like(U)
    sn = np.empty_like(s); yn = np.empty_like(y)
    Xn[0] = model.x0
    for t in range(model.N):
        dx = model.difference(X[t], Xn[t])
        Un[t] = U[t] + alpha * k[t] + K[t] @ dx
        sn[t] = s[t] + alpha * ks[t] + Ks[t] @ dx
        yn[t] = y[t] + alpha * ky[t] + Ky[t] @ dx
        Xn[t + 1] = model.step(Xn[t], Un[t])
        if not np.all(np.isfinite(Xn[t + 1])):
            return False, Xn, Un, sn, yn, None
    cn = model.constraints(Xn, Un)
    yn[:, : model.n_box] = -cn[:, : model.n_box]
    return True, Xn, Un, sn, yn, cn
