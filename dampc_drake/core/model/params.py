"""Quadrotor parameters (paper Sec. V-A, eq. 46-47) as one frozen, validated object.

State convention used throughout the package (13 numbers)::

    x = [p_W (3), q_WB (4, w x y z, body to world), v_B (3), w_B (3)]

and its 12-dimensional tangent ``[dp_W, dtheta_B, dv_B, dw_B]`` (``dtheta`` is a right
(body-frame) perturbation: ``q ⊕ dtheta = q ⊗ Exp(dtheta)``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# numba fast-math flags for the compiled kernels: none (strict IEEE 754 arithmetic). With the
# fast-math flags of earlier rounds ('reassoc', 'contract', ...) a kernel's rounding depended on
# what its process had compiled before, so results depended on the numba cache's history: a kernel
# without flags inherited those of the kernel that compiled it first (numba keys a compiled version
# by argument types only), and numba's x ** k subroutine was shared by fastmath and plain kernels
# (tests/test_compile_order.py). Measured: closed-loop logs made with a numba cache that a test run
# had filled differed from fresh-cache logs by up to 1e-10 in u (115 of 336 arrays, 1.5 s of
# scenarios 1-4; README "Numba's cache"); without the flags, 0 of 336. Cost: B4 step ratio
# 0.95-1.02 (benchmarks/phases.py, within its noise). Every kernel in dampc_drake/core still states
# its flags (FASTMATH or False) and squares by products; tests/test_architecture.py keeps every
# kernel without fast-math. ('nnan' / 'ninf' must never be used: LLVM would fold np.isfinite(...)
# to True and remove the overflow / NaN guards.) Numba's cache checks only a kernel's own source file:
# a change of FASTMATH must come with a change to every kernel module that uses it or calls such
# kernels (quadrotor.py, ipddp_kernels.py, ndob.py, lie.py, l1.py, state_estimator.py,
# quadrotor_eval.py, ...), or users must clear their caches; the generated robot kernels hash
# lie.py and this file (generic_model._dependency_sources).
FASTMATH = False

NX = 13
NDX = 12
NU = 4
ND = 6


def _as_array(name: str, value, shape) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape} ({value!r})")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of the quadrotor. Units in comments; validated on construction."""

    mass: float = 2.18  # kg
    inertia: tuple = (0.0406, 0.0416, 0.0813)  # kg m^2, diagonal, body frame about the CoM
    rotor_positions: tuple = (
        (0.16, 0.16, 0.0),
        (-0.16, 0.16, 0.0),
        (-0.16, -0.16, 0.0),
        (0.16, -0.16, 0.0),
    )  # m, body frame
    kappa: float = 0.016  # m, torque/thrust ratio c_m / c_f
    yaw_signs: tuple = (-1.0, 1.0, -1.0, 1.0)  # row 6 of B (eq. 47)
    u_min: float = 0.0  # N, per rotor
    u_max: float = 20.0  # N, per rotor
    gravity: float = 9.81  # m/s^2 along -z of the world frame
    #: m, propeller radius. The rotors sit 0.226 m from the centre, a 450 mm (motor-to-motor
    #: diagonal) frame, which flies 10-inch propellers: radius 0.127 m.
    prop_radius: float = 0.127

    def __post_init__(self):
        if not (np.isfinite(self.prop_radius) and self.prop_radius >= 0):
            raise ValueError(f"prop_radius must be a finite number >= 0 [m], got {self.prop_radius!r}")
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"mass must be a positive finite number [kg], got {self.mass!r}")
        J = np.array(self.inertia, dtype=float)
        if J.shape == (3,):
            J = np.diag(J)
        if J.shape != (3, 3) or not np.all(np.isfinite(J)):
            raise ValueError(f"inertia must be 3 diagonal entries or a 3x3 matrix, got {self.inertia!r}")
        if not np.allclose(J, J.T) or np.min(np.linalg.eigvalsh(J)) <= 0:
            raise ValueError(f"inertia must be symmetric positive definite, got {self.inertia!r}")
        r = _as_array("rotor_positions", self.rotor_positions, (4, 3))
        s = _as_array("yaw_signs", self.yaw_signs, (4,))
        if not np.all(np.abs(s) == 1):
            raise ValueError(f"yaw_signs must be +-1, got {self.yaw_signs!r}")
        if not (np.isfinite(self.kappa) and self.kappa > 0):
            raise ValueError(f"kappa must be positive [m], got {self.kappa!r}")
        if not (np.isfinite(self.u_min) and np.isfinite(self.u_max) and self.u_max > self.u_min >= 0):
            raise ValueError(f"need 0 <= u_min < u_max, got u_min={self.u_min!r}, u_max={self.u_max!r}")
        if not (np.isfinite(self.gravity) and self.gravity >= 0):
            raise ValueError(f"gravity must be >= 0 [m/s^2], got {self.gravity!r}")
        # Normalise to hashable tuples so the object stays immutable.
        object.__setattr__(self, "inertia", tuple(map(tuple, J.tolist())))
        object.__setattr__(self, "rotor_positions", tuple(map(tuple, r.tolist())))
        object.__setattr__(self, "yaw_signs", tuple(s.tolist()))
        if np.linalg.matrix_rank(self.allocation[2:, :]) < 4:
            raise ValueError("rotor layout gives a singular thrust/torque allocation")

    @property
    def J(self) -> np.ndarray:
        """3x3 inertia matrix [kg m^2]."""
        return np.array(self.inertia)

    @property
    def r(self) -> np.ndarray:
        """(4, 3) rotor positions [m]."""
        return np.array(self.rotor_positions)

    @property
    def allocation(self) -> np.ndarray:
        """B of eq. 47 (6x4): rotor thrusts -> body wrench (force xyz, torque xyz)."""
        r = self.r
        B = np.zeros((6, 4))
        B[2, :] = 1.0
        B[3, :] = r[:, 1]
        B[4, :] = -r[:, 0]
        B[5, :] = self.kappa * np.array(self.yaw_signs)
        return B

    @property
    def collision_radius(self) -> float:
        """Radius [m] of the airframe's bounding sphere about the CoM: the farthest rotor's
        distance from the centre plus the propeller radius (0.226 + 0.127 = 0.353 m by default).
        The default vehicle radius of the obstacle constraints and the clearance metrics."""
        return float(np.max(np.linalg.norm(self.r, axis=1)) + self.prop_radius)

    @property
    def hover_thrust(self) -> float:
        """Per-rotor hover thrust m g / 4 [N]."""
        return self.mass * self.gravity / 4.0

    @property
    def mass_matrix(self) -> np.ndarray:
        """Generalized inertia of eq. 46, diag(m I, J) (6x6)."""
        M = np.zeros((6, 6))
        M[:3, :3] = self.mass * np.eye(3)
        M[3:, 3:] = self.J
        return M

    def with_(self, **changes) -> "QuadrotorParams":
        """Copy with fields replaced (validated)."""
        from dataclasses import replace

        return replace(self, **changes)


def hover_state(p=(0.0, 0.0, 0.0)) -> np.ndarray:
    """State at rest at position p with identity attitude."""
    x = np.zeros(NX)
    x[:3] = p
    x[3] = 1.0
    return x


def check_state(x, name: str = "state") -> np.ndarray:
    """Validate a 13-vector state (size, finiteness, quaternion norm); return a float copy."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (NX,):
        raise ValueError(f"{name} must have shape ({NX},) [p, q(wxyz), v_B, w_B], got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise ValueError(f"{name} has non-finite entries at indices {bad}: {arr[bad]}")
    nq = np.linalg.norm(arr[3:7])
    if abs(nq - 1.0) > 1e-3:
        raise ValueError(f"{name} quaternion must be unit norm, got norm {nq:.6g}")
    return arr.copy()
