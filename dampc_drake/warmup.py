"""First-run compile of the numba kernels of a ``dampc run``, split over the worker processes.

Every controller of a quadrotor scenario runs the MPC of ``core/control/mpc.py``, so with an empty
numba cache each worker process of ``runner._simulate_all`` compiled the same solver kernels
(``core/model/quadrotor.py``, ``core/solver/ipddp_kernels.py``) at the same time: twice the CPU
for the wall time of one compile. Instead, when the cache is cold, the pool's two workers first
compile one *lane* each (``warm_lane``): disjoint sets of kernels of about equal compile time,
written to the numba cache (``cache=True``), from which the other worker then loads them at its
first call. Lane 0 holds the model kernels (``rollout`` first, then ``step``, ``linearize``),
the backward pass, both cost-derivative kernels (they share the velocity map and ``quat_log``), the
solver's box and finiteness kernels and the MPC tick's checks; lane 1 first the kernels that share no
callee with lane 0 (the L1 update, the reference plant's step helpers ``core/model/plant_io.py``,
``core/model/state_maps.py``), then the constraint kernel, the metrics' ``lie.state_difference``
(``metrics.py``), the VJP optimality kernel, the linearised optimality test ``kkt_residual``, the
warm start's shift, the interior-point bookkeeping kernels (merit, trial, start duals), the cost,
the fused forward pass and the NDOB update:
by the time it reaches the forward pass, lane 0 has written the model's step helpers
(``_step_into`` and its callees, compiled for ``rollout``) to the cache, and lane 1 loads them
instead of compiling them a second time. The lanes' kernels copy arrays element by element, no
array-to-slice assignment, whose shape-error formatting (numba's string kernels, about 1-2 s of
CPU per process and fastmath setting) would otherwise compile in every lane that has one. Every
kernel the closed loop of a quadrotor scenario calls from Python is in a lane, so no worker
compiles one of them at the start of its runs.

A lane calls each kernel once with arguments built the way the run builds them (the MPC's own
``QuadrotorOcp`` and ``QuadrotorKernels``, ``IpddpSolver._backward``, the observers' kernel
arguments), so the signature it compiles is the one the run uses
(``tests/test_warmup.py`` checks that a warmed-up run compiles no kernel twice). A lane is only an
optimisation: it never raises into the run (a kernel it misses is compiled at its first call, as
before), and ``cold_cache`` is False when the cache cannot be written (then numba compiles in
memory in every process and a lane would save nothing).
"""
from __future__ import annotations

import os

import numpy as np

LANES = 2
MESSAGE = "dampc: compiling kernels, first run only ..."


def _lane_dispatchers(lane: int) -> tuple:
    """The kernels ``warm_lane(lane)`` compiles at top level in every run (what ``cold_cache``
    looks up; the reference plant's step helpers are ``_plant_dispatchers``)."""
    from dampc_drake.core.model import quadrotor
    from dampc_drake.core.solver import ipddp_kernels

    if lane == 0:
        from dampc_drake.core.control import mpc
        from dampc_drake.core.solver import ocp

        k = ipddp_kernels
        return (quadrotor.linearize, quadrotor.rollout, quadrotor.step, k.backward_pass,
                k.into_box, k.all_finite, k.step_finite,
                mpc._plan_ok, mpc._state_ok, mpc._start_ok, mpc._clipped_row,
                k.quad_cost_grad, k.quad_cost_derivs, ocp._tick_data_ok)
    from dampc_drake.core.model import lie
    from dampc_drake.core.solver import warmstart

    k = ipddp_kernels
    return (k.quad_forward, k.quad_constraints, k.quad_cost, k.quad_kkt_residual, k.kkt_residual,
            warmstart._shift_iterate_into, k.merit_terms, k.trial_terms, k.start_duals, lie.state_difference,
            lie.quat_to_rot)


def _plant_dispatchers(plant: str) -> tuple:
    """The step helpers of the reference plant ``plant`` (``Scenario.plant``) that lane 1 compiles
    (``_plant_step``): the MuJoCo plant's (``core/model/plant_io.py``, ``core/model/state_maps.py``);
    none for the Drake plant, whose only kernel, ``lie.quat_to_rot``, is in lane 1 anyway. A run
    on the Drake plant never compiles the MuJoCo helpers, so ``cold_cache`` must not ask for them
    (it would find the cache cold at every run)."""
    if plant != "mujoco":
        return ()
    from dampc_drake.core.model import plant_io, state_maps

    return (state_maps.free_joint_state_into, plant_io.prepare_step, plant_io.finish_step)


def cold_cache(plant: str = "mujoco") -> bool:
    """True when some lane kernel of a run on the reference plant ``plant`` has no entry in a
    writable numba cache (the first run after an install, or after a kernel's source changed:
    numba's index is stamped with the source file's modification time and size). False when every
    one has an entry, or when a cache directory is not writable, or numba's cache internals are not
    as expected (then nothing is warmed up)."""
    try:
        cold = False
        for disp in (*(d for lane in range(LANES) for d in _lane_dispatchers(lane)), *_plant_dispatchers(plant)):
            cache = disp._cache
            if not os.access(cache._cache_path, os.W_OK):
                return False
            if not cache._cache_file._load_index():
                cold = True
        return cold
    except Exception:  # noqa: BLE001 - unknown numba layout: behave as without a warm-up
        return False


def warm_lane(lane: int, scenario, controllers) -> None:
    """Compile (or load) lane ``lane``'s kernels by calling each once on one problem of
    ``scenario`` (its MPC settings, first controller's horizon and obstacles). ``controllers``:
    the run's controller names (the NDOB and L1 kernels only when a controller uses them)."""
    from dampc_drake import controllers as registry
    from dampc_drake.closed_loop import mpc_settings_for, ndob_params_for
    from dampc_drake.core.control.mpc import MpcController
    from dampc_drake.core.model.params import hover_state
    from dampc_drake.core.solver import ipddp_kernels as kern
    from dampc_drake.core.solver.ipddp import IpddpSolver
    from dampc_drake.core.solver.ocp_model import Derivatives
    from dampc_drake.core.solver.quadrotor_eval import _linearize_kernel

    params = scenario.vehicle
    ctrl = MpcController(mpc_settings_for(scenario, controllers[0], params), scenario.reference, params)
    x0 = hover_state(scenario.p0)
    names = set(controllers)
    if lane == 1:
        # first the kernels that share no callee with lane 0 (the L1 update, the reference plant's
        # step helpers): meanwhile lane 0 compiles the model's step helpers (``_step_into``,
        # ``_cont_r``, ``_write_dRv``, ...) with ``rollout`` and ``ocp._tick_data_ok`` with
        # ``build_ocp`` and writes them to the cache, from which this lane's forward pass and NDOB
        # update then load them instead of compiling them a second time (about 4 s of CPU)
        if "l1-nmpc" in names:
            from dampc_drake.core.control.l1 import L1Augmentation

            aug = L1Augmentation(params, scenario.controller_config("l1-nmpc").l1_params())
            s0 = aug.initial(x0)
            s0.flags.writeable = False  # systems/l1_system reads Drake's discrete state: a read-only view
            aug.update(s0, x0.copy(), ctrl.hover.copy())
        _plant_step(scenario, params, x0, ctrl.hover)
    ocp = ctrl.build_ocp(x0, 0.0)
    k = ocp._kernels()
    N, nc = ocp.N, ocp.nc
    U = np.tile(ctrl.hover, (N, 1))
    X = np.tile(x0, (N + 1, 1))  # the hover rollout, without compiling lane 0's rollout in lane 1
    s, y = np.full((N, nc), 0.1), np.full((N, nc), 0.1)
    b = k.buf
    if lane == 0:
        X = k.rollout(U)
        ctrl.model.step(x0, U[0], ctrl.settings.period, d_W=ocp.d_W, d_B=ocp.d_B)
        A, B = _linearize_kernel(X, U, ocp.d_W, k.dB, ocp.dt, *k.arr)  # as QuadrotorKernels.derivatives
        derivs = Derivatives(A, B, *(np.zeros_like(b[key]) for key in
                                     ("lx", "lu", "lxx", "luu", "lux", "VxN", "VxxN", "c", "cx", "cu")))
        ok, gains, dV, _ = IpddpSolver(ctrl.settings.solver_options)._backward(derivs, s, y, 0.1, 1e-6)
        # the solver's box and finiteness kernels and the MPC tick's checks, with the argument types
        # of core/solver/ipddp.py and core/control/mpc.py
        from dampc_drake.core.control.mpc import _clipped_row, _plan_ok, _start_ok, _usable_state

        lo, hi = ocp.input_bounds()
        kern.into_box(U.copy(), np.asarray(lo, float), np.asarray(hi, float))
        kern.all_finite(X)
        kern.step_finite(dV, gains.k, gains.ks, gains.ky)
        _plan_ok(U, X, float(params.u_min), float(params.u_max))
        _usable_state(x0)
        _start_ok(x0, np.zeros(6))
        _clipped_row(U, float(params.u_min), float(params.u_max))
        if ctrl.obstacles:  # the tick's all-clear test of the recovery profile (core/control/mpc.py)
            from dampc_drake.core.solver.ocp import no_start_violation, obstacle_columns
            no_start_violation(x0, *obstacle_columns(ctrl.obstacles))
        # the cheap optimality test's cost gradient (QuadrotorKernels.optimality; its VJP is in lane 1)
        kern.quad_cost_grad(X, U, ocp.p_ref, ocp.v_ref, ocp.u_ref, k.W, ocp.dt, b["gx"], b["gu"], b["gN"])
        kern.quad_cost_derivs(X, U, ocp.p_ref, ocp.v_ref, ocp.u_ref, k.W, ocp.dt, b["lx"], b["lu"], b["lxx"],
                              b["luu"], b["lux"], b["VxN"], b["VxxN"])  # as QuadrotorKernels.derivatives
        return
    gains = tuple(np.zeros(shape) for shape in ((N, 4), (N, 4, 12), (N, nc), (N, nc, 12), (N, nc), (N, nc, 12)))
    k.constraints(X, U)
    from dampc_drake.core.model.lie import state_difference

    state_difference(x0.copy(), x0.copy())  # as metrics.py: two contiguous rows of the logs
    # the VJP optimality kernel, called as QuadrotorKernels.optimality calls it (with gains)
    kern.quad_kkt_residual(X, U, b["gx"], b["gu"], b["gN"], k.obs, k.relax, k.chord, k.umin, k.umax, ocp.d_W, k.dB,
                           ocp.dt, *k.arr, s, y, 0.1, gains[1], np.zeros(3))
    # the cheap optimality test without and with gains (IpddpSolver) and the warm start's shift
    # (core/solver/warmstart.py), on the argument types lane 0's linearisation and backward pass give
    # (moved here from lane 0 to even out the lanes' compile times; they share _max_abs and
    # _store_errors with the VJP kernel)
    from dampc_drake.core.model.params import NDX, NU
    from dampc_drake.core.solver.warmstart import _shift_iterate_into

    A, B, c, err = np.zeros((N, NDX, NDX)), np.zeros((N, NDX, NU)), np.full((N, nc), -0.1), np.zeros(3)
    kkt_args = (A, B, b["lx"].copy(), b["lu"].copy(), b["VxN"].copy(), c, b["cx"].copy(), b["cu"].copy(), s, y, 0.1)
    kern.kkt_residual(*kkt_args, kern.NO_GAINS, err)
    kern.kkt_residual(*kkt_args, gains[1], err)
    K2 = gains[1].reshape(N, -1)
    _shift_iterate_into(U, s, y, K2, 0, 0.1, np.empty_like(U), np.empty_like(s), np.empty_like(y), np.empty_like(K2))
    # the interior-point bookkeeping kernels of core/solver/ipddp.py (also moved from lane 0)
    from dampc_drake.core.solver.ipddp import _NO_ROWS

    kern.merit_terms(c, y, ocp.n_box)
    kern.trial_terms(s, y, s.copy(), y.copy(), c, 0.01, ocp.n_box)
    opt = ctrl.settings.solver_options
    kern.start_duals(c, _NO_ROWS, _NO_ROWS, ocp.n_box, opt.y0, 0.1, opt.s0, opt.central_start,
                     np.empty((N, nc)), np.empty((N, nc)))
    k.cost(X, U)
    k.forward(X, U, s, y, gains, 1.0)  # (the model's step helpers: from lane 0's cache entries by now)
    if any(registry.get(c).mpc_mode == "da" for c in names):
        from dampc_drake.core.estimation.ndob import QuadrotorNdob, ndob_tick_kernel

        obs = QuadrotorNdob(params, ndob_params_for(scenario, params))
        # as systems/ndob_system.NdobSystem._update: the discrete state (writable), two port values
        state = np.concatenate([x0, np.zeros(6)])
        ndob_tick_kernel(state, x0.copy(), ctrl.hover.copy(), 1.0, *obs.kernel_args)


def _plant_step(scenario, params, x0, hover) -> None:
    """One discrete update of the scenario's reference plant (``systems/plants.make_plant``, as
    ``closed_loop`` builds it), so its compiled step helpers get the argument types of the run
    (MuJoCo's views of ``MjData``, Drake's state vectors)."""
    from dampc_drake.systems.plants import make_plant

    plant = make_plant(scenario.plant, params, scenario.plant_dt, initial_state=x0)
    context = plant.CreateDefaultContext()
    plant.GetInputPort("rotor_thrust").FixValue(context, hover)
    plant.GetInputPort("disturbance_wrench").FixValue(context, np.zeros(6))
    plant.EvalUniquePeriodicDiscreteUpdate(context)


def try_warm_lane(lane: int, scenario, controllers) -> str | None:
    """``warm_lane`` that never raises (a pool task): None, or the one-line cause of a failure."""
    try:
        warm_lane(lane, scenario, controllers)
        return None
    except Exception as exc:  # noqa: BLE001 - the run compiles what the lane missed
        return f"{type(exc).__name__}: {exc}"
