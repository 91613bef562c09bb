"""The interface every solver adapter of ``benchmarks/solver.py`` implements (``Peer``) and the
result of one solve (``Solve``).

The driver (``benchmarks/solver.py``) calls, per benchmark problem of ``benchmarks/problems.py``
that ``handles(problem)`` accepts: ``setup(problem)``; then for a cold problem ``solve_cold(U0)``
``--repeats`` times, for a receding-horizon one ``start_mpc()`` (untimed) and ``solve_warm(x)``
once per MPC step (timed by the driver: shift of the previous solution plus the solve). Every
cost is re-scored by the driver with our RK4 (``problems.score``), never taken from the peer.
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np


@dataclass
class Solve:
    """One solve: the inputs (N, 4), the iterations, a status string and, for cold solves, the
    wall time of the solve proper [s] (NaN where the driver times the call itself)."""

    U: np.ndarray
    iterations: int
    status: str
    seconds: float = float("nan")


@runtime_checkable
class Peer(Protocol):
    name: ClassVar[str]
    requires: ClassVar[tuple]  # importable modules the adapter needs

    @classmethod
    def available(cls) -> bool:
        """True when every module of ``requires`` can be imported."""

    def check(self) -> dict | None:
        """Entries of a self-check to record in ``_meta`` (None: nothing to record)."""

    def skip_reason(self) -> str | None:
        """Why this peer must not be timed (its model disagrees with ours), or None."""

    def handles(self, problem) -> bool:
        """Whether this solver runs ``problem`` (e.g. BoxFDDP has no state constraints)."""

    def setup(self, problem) -> None:
        """Build (or fetch from a cache) what solving ``problem`` needs; later calls solve it."""

    def solve_cold(self, U0: np.ndarray) -> Solve:
        """Solve the set-up problem from its start state and the input guess ``U0`` (timed)."""

    def start_mpc(self) -> None:
        """Cold solve from the hover guess that the first MPC step shifts (not timed)."""

    def solve_warm(self, x: np.ndarray) -> Solve:
        """One MPC step from state ``x``: shift the previous solution by ``MPC_DT`` and solve."""


class PeerBase:
    """Defaults of the optional parts of ``Peer``."""

    name: ClassVar[str] = ""
    requires: ClassVar[tuple] = ()

    @classmethod
    def available(cls) -> bool:
        return not cls.missing()

    @classmethod
    def missing(cls) -> list:
        """The modules of ``requires`` that cannot be imported."""
        return [m for m in cls.requires if importlib.util.find_spec(m) is None]

    def check(self) -> dict | None:
        return None

    def skip_reason(self) -> str | None:
        return None

    def handles(self, problem) -> bool:
        return True
