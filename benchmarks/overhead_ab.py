"""Same-process A/B of the Python around each MPC solve and of the NDOB tick: a baseline copy of
the package against this tree, interleaved round by round, so both see the same machine load.

The baseline is the package of another commit copied under the name ``dampc_base`` (its core
and systems modules import each other relatively, so they load under that name)::

    mkdir -p /tmp/basepkg && git archive main dampc_drake | tar -x -C /tmp/basepkg
    mv /tmp/basepkg/dampc_drake /tmp/basepkg/dampc_base
    BASE_PKG_DIR=/tmp/basepkg python benchmarks/overhead_ab.py [ROUNDS] [JSON]

Rows: building the OCP and its compiled evaluator (``MpcController.build_ocp`` + kernels) with 0
and 1 obstacle, one warm DA-MPC step (``MpcController.step``) and one ``NdobSystem`` tick in a
Simulator; medians over the rounds and the median of the per-round ratios ours / base.
"""
import sys, os, time, importlib, json, numpy as np
sys.path.insert(0, os.environ.get("BASE_PKG_DIR", "/tmp/basepkg"))
def load(pkg):
    m = lambda n: importlib.import_module(f"{pkg}.{n}")
    return dict(mpc=m("core.control.mpc"), ocp=m("core.solver.ocp"), params=m("core.model.params"), quad=m("core.model.quadrotor"),
                ndobsys=m("systems.ndob_system"), ndob=m("core.estimation.ndob"))
PK = {"base": load("dampc_base"), "ours": load("dampc_drake")}
from pydrake.systems.analysis import Simulator
class Ref:
    def values(self, ts): ts = np.asarray(ts); return np.stack([1.5*np.sin(ts), 0.3*ts, np.ones_like(ts)], 1)
    def velocities(self, ts): ts = np.asarray(ts); return np.stack([1.5*np.cos(ts), 0.3+0*ts, 0*ts], 1)
    def value(self, t): return self.values([t])[0]
    def velocity(self, t): return self.velocities([t])[0]
def T(f, n):
    f(); t = time.perf_counter()
    for _ in range(n): f()
    return (time.perf_counter() - t) / n * 1e6
def setup(M, nobs):
    P = M["params"].QuadrotorParams()
    obs = tuple(M["ocp"].ObstacleConstraint("sphere", (3.0 + i, 0.5 * i, 1.0), 0.3) for i in range(nobs))
    S = M["mpc"].MpcSettings(mode="da", obstacles=obs, tightening=0.05)
    c = M["mpc"].MpcController(S, Ref(), P)
    x = M["params"].hover_state((0, 0, 1))
    st = c.initial_plan(x)
    d = np.array([0.5, -0.3, 0.2, 0.01, -0.02, 0.0])
    return c, x, st, d
def ndob_sim(M):
    P = M["params"].QuadrotorParams()
    s = M["ndobsys"].NdobSystem(P, M["ndob"].NdobParams(), initialize_from_plant=False)
    sim = Simulator(s); ctx = sim.get_mutable_context()
    x_r = M["params"].hover_state((0, 0, 1)); x_r[7:] = [0.1, -0.2, 0.05, 0.3, -0.1, 0.2]
    s.set_initial_state(ctx, x_r)
    s.GetInputPort("plant_state").FixValue(ctx, x_r); s.GetInputPort("applied_input").FixValue(ctx, np.full(4, P.hover_thrust))
    sim.AdvanceTo(0.01)
    def run(steps=2000):
        t0 = time.perf_counter(); sim.AdvanceTo(ctx.get_time() + steps * 1e-3); return (time.perf_counter() - t0) / steps * 1e6
    return run
res = {k: {} for k in PK}
rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
setups = {k: {n: setup(M, n) for n in (0, 1)} for k, M in PK.items()}
nd = {k: ndob_sim(M) for k, M in PK.items()}
loads = [os.getloadavg()[0]]
for r in range(rounds):
    for k in PK:
        for n in (0, 1):
            c, x, st, d = setups[k][n]
            res[k].setdefault(f"build_ocp+evaluator obs={n}", []).append(T(lambda: c.build_ocp(x, 0.1, d)._kernels(), 300))
            res[k].setdefault(f"MPC step (warm) obs={n}", []).append(T(lambda: c.step(x, 0.1, st.warm, d_hat_B=d), 60))
        res[k].setdefault("NdobSystem tick in Simulator", []).append(nd[k]())
    loads.append(os.getloadavg()[0])
out = {"loadavg_1min_during": loads, "rows": {}}
for key in res["base"]:
    b, o = np.median(res["base"][key]), np.median(res["ours"][key])
    ratio = np.median(np.array(res["ours"][key]) / np.array(res["base"][key]))
    out["rows"][key] = {"base_us": float(b), "ours_us": float(o), "ratio_ours_over_base": float(ratio)}
    print(f"{key:34s} base {b:9.1f} us  ours {o:9.1f} us  ratio {ratio:.3f}")
print("load", loads)
if len(sys.argv) > 2: json.dump(out, open(sys.argv[2], "w"), indent=2)
