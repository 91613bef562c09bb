"""The solver's fused quadrotor steps (``core.solver.ipddp``, "Fused steps"; the drivers of
``core.solver.quadrotor_eval``) give bit for bit the iterates, statuses, iteration counts, callback
values and results of the Python path (the same model with ``fused_steps`` hidden), on cold solves,
an obstacle problem, the warm MPC loop of B4-obs, and in the cases that fall
back to the Python path (a failed Cholesky, a rejected full step, a non-finite initial rollout; an
attitude reference keeps the Python path). Not tested here (it needs two processes with empty numba
caches, about a minute of compiling each): that the drivers' first compile leaves the kernels of
the Python path as a Python-only process compiles them (``core.solver.quadrotor_eval``, drivers'
comment; checked by hand against the base commit with ``benchmarks/phases.py``)."""
import numpy as np
import pytest

from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.model.params import QuadrotorParams
from dampc_drake.core.model.quadrotor import QuadrotorModel
from dampc_drake.core.solver.warmstart import shifted_warm_start

from benchmarks.problems import MPC_DT, MPC_SUBSTEPS, crossing_guess, problem


class _NoFused:
    """Proxy of an OcpModel without ``fused_steps`` (the solver's Python path)."""

    def __init__(self, model):
        self._m = model

    def __getattr__(self, name):
        if name == "fused_steps":
            raise AttributeError(name)
        return getattr(self._m, name)


class _Recording:
    """Proxy of a model whose fused drivers record the codes of ``backward_full_step`` / ``start``."""

    def __init__(self, model, log):
        self._m, self._log = model, log

    def __getattr__(self, name):
        if name != "fused_steps":
            return getattr(self._m, name)
        kern, log = self._m.fused_steps(), self._log
        if kern is None:
            return lambda: None

        class _K:
            def __getattr__(self, n):
                f = getattr(kern, n)
                if n not in ("start", "backward_full_step"):
                    return f

                def rec(*a):
                    out = f(*a)
                    log.append((n, out[0]))
                    return out
                return rec
        return lambda: _K()


def _assert_identical(a, b, info):
    assert (a.status, a.iterations, a.message) == (b.status, b.iterations, b.message), info
    for f in ("X", "U", "s", "y", "K"):
        va, vb = getattr(a, f), getattr(b, f)
        assert (va is None) == (vb is None), (f, info)
        if va is not None:
            assert va.shape == vb.shape and np.array_equal(va, vb, equal_nan=True), (f, info)
    for f in ("mu", "cost", "kkt_error", "max_violation", "initial_violation"):
        va, vb = getattr(a, f), getattr(b, f)
        assert va == vb or (np.isnan(va) and np.isnan(vb)), (f, va, vb, info)


def _both(ocp, options=None, **kw):
    """Solve with the fused path and with the Python path; returns (fused, python, infos_f, infos_p, log)."""
    out = []
    log = []
    for model in (_Recording(ocp, log), _NoFused(ocp)):
        infos = []
        res = IpddpSolver(options or IpddpOptions(tol=1e-7), callback=infos.append).solve(model, **kw)
        out.append((res, infos))
    (a, ia), (b, ib) = out
    return a, b, ia, ib, log


@pytest.mark.parametrize("name", ["B1", "B2", "B2-cross", "B3"])
def test_fused_cold_solves_bit_identical(name):
    ocp = problem(name).ocp()
    U0 = crossing_guess() if name == "B2-cross" else None
    a, b, ia, ib, log = _both(ocp, U0=U0)
    _assert_identical(a, b, name)
    assert ia == ib  # every IterationInfo, value for value
    assert a.status == "converged" and ("start", 0) in log and ("backward_full_step", 2) in log, log


def test_fused_attitude_reference_bit_identical():
    q = np.array([np.cos(0.3), 0.0, np.sin(0.1), np.sin(0.3)])
    ocp = problem("B1").ocp(q_ref=q / np.linalg.norm(q))
    a, b, ia, ib, log = _both(ocp)
    _assert_identical(a, b, "q_ref")
    assert ia == ib and a.status == "converged"
    assert ocp.fused_steps() is None and not log  # the attitude terms keep the Python path


def test_fused_rejected_full_steps_fall_back_to_the_line_search():
    """B2-cross (a guess through the obstacle): full steps the filter or the fraction to boundary
    rejects; the line search then goes on at alpha = 1/2, with the Python path's iterates."""
    ocp = problem("B2-cross").ocp()
    a, b, ia, ib, log = _both(ocp, U0=crossing_guess())
    _assert_identical(a, b, "B2-cross")
    assert ia == ib
    shortened = [i for i in ia if i.alpha < 1.0]
    assert shortened, "no shortened step: the case does not exercise the fallback"


def test_fused_failed_cholesky_falls_back_to_the_rho_loop():
    """A negative initial regularisation (rho0 = -1e3) makes Q̂uu + rho I indefinite: the fused
    backward pass reports code 0 and the Python rho loop continues from the next rho (1e-6); the
    iterates are the Python path's."""
    ocp = problem("B2").ocp()
    a, b, ia, ib, log = _both(ocp, IpddpOptions(tol=1e-7, rho0=-1e3))
    _assert_identical(a, b, "rho0 < 0")
    assert ia == ib and a.status == "converged"
    assert log.count(("backward_full_step", 0)) >= 1, log


def test_fused_nonfinite_initial_rollout_falls_back():
    ocp = problem("B1").ocp()
    U0 = np.full((ocp.N, ocp.nu), 1e300)  # clipped into the box: finite; huge d_W makes the rollout overflow
    ocp_bad = problem("B1").ocp(d_W=np.full(6, 1e308))
    a, b, _, _, log = _both(ocp_bad, U0=U0)
    _assert_identical(a, b, "overflow")
    assert a.status == "failed" and ("start", 1) in log, (a.status, a.message, log)
    with pytest.raises(ValueError, match="finite"):
        IpddpSolver().solve(ocp, U0=np.full((ocp.N, ocp.nu), np.nan))


@pytest.mark.parametrize("name", ["B4-obs"])
def test_fused_warm_mpc_loop_bit_identical(name):
    """The warm-started MPC loop (B4 protocol, 60 steps): plans, statuses, iterations and warm
    starts bit-identical between the fused and the Python path."""
    inst = problem(name)
    model = QuadrotorModel(QuadrotorParams())
    solver = IpddpSolver(IpddpOptions(tol=1e-4, max_iter=30))
    x, warm = inst.x0.copy(), None
    for i in range(60):
        ocp = inst.ocp(x)
        a = solver.solve(ocp, warm=warm)
        b = solver.solve(_NoFused(inst.ocp(x)), warm=warm)
        _assert_identical(a, b, f"{name} step {i}")
        for _ in range(MPC_SUBSTEPS):
            x = model.step(x, a.U[0], MPC_DT / MPC_SUBSTEPS)
        warm = shifted_warm_start(a, MPC_DT, ocp.dt, mu_floor=1e-4)
