"""The line search's trial terms (``core.solver.ipddp_kernels.trial_terms``) carry the largest
constraint value of the trial, which ``IpddpSolver._accept`` stores as the iterate's ``c_max``
instead of a numpy reduction: it must be ``np.max`` of the trial's constraints, NaN included."""
import numpy as np

from dampc_drake.core.model.params import hover_state
from dampc_drake.core.solver import ipddp_kernels as kern
from dampc_drake.core.solver.ipddp import IpddpOptions, IpddpSolver
from dampc_drake.core.solver.ocp import ObstacleConstraint, QuadrotorOcp


def test_trial_terms_max_is_np_max_and_its_merit_terms_unchanged():
    rng = np.random.default_rng(11)
    for trial in range(200):
        N, nc = rng.integers(1, 25), rng.integers(1, 12)
        nb = int(rng.integers(0, nc + 1))
        s, y = rng.uniform(0.1, 1.0, (N, nc)), rng.uniform(0.1, 1.0, (N, nc))
        sn, yn = s * rng.uniform(0.5, 2.0, (N, nc)), y * rng.uniform(0.5, 2.0, (N, nc))
        cn = rng.normal(size=(N, nc)) * 10.0 ** rng.uniform(-3, 1)
        if trial % 5 == 0:
            cn = -np.abs(cn)  # all feasible: a negative maximum
        if trial % 7 == 0:
            cn[rng.integers(N), rng.integers(nc)] = np.nan
        ok, logsum, theta, cmax = kern.trial_terms(s, y, sn, yn, cn, 0.01, nb)
        assert ok
        np.testing.assert_equal(cmax, np.max(cn))  # NaN where np.max gives NaN
        np.testing.assert_equal((logsum, theta), kern.merit_terms(cn, yn, nb))
        bad = yn.copy()
        bad[0, 0] = 0.001 * y[0, 0]  # fraction to boundary violated
        assert kern.trial_terms(s, y, sn, bad, cn, 0.01, nb)[0] is False


def test_solver_iterate_c_max_is_the_max_of_its_constraints():
    """Through the solver: every accepted iterate's c_max equals max c of that iterate (an
    obstacle start that is relaxed, so c_max changes sign over the solve)."""
    seen = []
    solver = IpddpSolver(IpddpOptions(tol=1e-6, max_iter=200))
    accept = solver._accept

    def checked(model, it, trial):
        accept(model, it, trial)
        seen.append((it.c_max, float(np.max(it.c))))

    solver._accept = checked
    ocp = QuadrotorOcp(x0=hover_state((1.0, 0.0, 1.0)), p_ref=np.array([0.0, 0.0, 0.5]), N=20, dt=0.05,
                       obstacles=(ObstacleConstraint("sphere", (0.5, 0.0, 0.75), 0.2),))
    res = solver.solve(ocp)
    assert res.status == "converged" and len(seen) >= 3
    for got, want in seen:
        assert got == want
