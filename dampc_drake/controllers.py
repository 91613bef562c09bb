"""The controllers compared in the paper (Sec. V-A), as one registry: name -> wiring function.

Every controller shares the MPC system (``systems/mpc_system.py``, the cost and solver of
``core/control/mpc.py``); the registry says what each adds around it:

* ``vanilla-mpc``: Problem 1 (measured start state, no disturbance model): MPC -> plant;
* ``l1-nmpc``: the vanilla MPC -> L1 adaptive augmentation (``systems/l1_system.py``, 1 kHz) -> plant;
* ``da-mpc``: Problem 2 (eq. 37): NDOB (``systems/ndob_system.py``, 1 kHz) feeding the MPC its
  nominal state x_n and the estimate d_hat; obstacles tightened by the eq. 45 radius.

A wiring function receives a :class:`Wiring` (the builder, the scenario, the nominal vehicle, the
controller's :class:`ControllerConfig` and the ports of the loop around it, built by
``closed_loop.build_diagram``), adds its own systems and returns the output port of the input
the plant gets. Adding a controller is one :class:`ControllerEntry` in ``REGISTRY``; the
scenario schema, ``runner.check_controllers`` and the CLI's list read their names from here.

This module imports no Drake at import time (``schema.py`` reads ``NAMES``); the systems are
imported by the wiring functions.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable


@dataclass(frozen=True)
class ControllerConfig:
    """Gains of one controller as data: overrides of the typed defaults in the core.

    Each mapping holds fields of one core dataclass and replaces them on its defaults, so the
    defaults stay written once: ``mpc`` -> ``core.control.mpc.MpcSettings`` (``weights``: fields of
    ``core.solver.ocp.QuadrotorCostWeights`` replaced on ``core.control.mpc.MPC_WEIGHTS``; ``tol``,
    ``max_iter``, ``cold_max_iter``, ``mu_floor``, ``time_budget_s``, and the opt-in recovery
    options ``warm_start`` and ``fallback_filter``), ``ndob`` ->
    ``core.estimation.ndob.NdobParams`` (``K``, ``kp``; gamma^2 stays the scenario's ``ndob_gamma2``),
    ``l1`` -> ``core.control.l1.L1Params``. Validated by ``schema.ControllerConfigDoc``."""

    mpc: dict = field(default_factory=dict)
    ndob: dict = field(default_factory=dict)
    l1: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, data) -> "ControllerConfig":
        if isinstance(data, ControllerConfig):
            return data
        return cls(**{k: dict(v or {}) for k, v in (data or {}).items()})

    def to_dict(self) -> dict:
        return {k: v for k, v in (("mpc", self.mpc), ("ndob", self.ndob), ("l1", self.l1)) if v}

    def mpc_fields(self) -> dict:
        """Keyword arguments for ``core.control.mpc.MpcSettings`` (weights as a ``QuadrotorCostWeights``)."""
        out = {k: (tuple(v) if isinstance(v, list) else v) for k, v in self.mpc.items() if k != "weights"}
        if "weights" in self.mpc:
            from .core.control.mpc import MPC_WEIGHTS

            out["weights"] = dataclasses.replace(MPC_WEIGHTS, **{k: tuple(v) for k, v in self.mpc["weights"].items()})
        return out

    def ndob_params(self, base):
        """``base`` (a ``core.estimation.ndob.NdobParams``) with this config's ``ndob`` fields replaced."""
        if not self.ndob:
            return base
        return dataclasses.replace(base, **{k: (tuple(v) if isinstance(v, list) else v) for k, v in self.ndob.items()})

    def l1_params(self):
        from .core.control.l1 import L1Params

        return L1Params(**self.l1)


@dataclass
class Wiring:
    """The loop a controller plugs into (built by ``closed_loop.build_diagram``)."""

    builder: object  # pydrake DiagramBuilder
    scenario: object  # dampc_drake.scenario.Scenario
    params: object  # core.model.params.QuadrotorParams: the controllers' nominal vehicle
    config: ControllerConfig
    measured: object  # OutputPort: the plant state, or the state estimate (realistic loop)
    mpc: object  # systems.mpc_system.MpcSystem
    mpc_u: object  # OutputPort: the MPC's input after the compute latency
    plant_u: object  # InputPort: where the applied input goes
    thrust: object  # OutputPort of the rotors' actual thrust (rotor lag) or None
    x0: object  # (13,) initial state
    logs: dict  # name -> VectorLogSink; a controller adds its own


def _wire_vanilla(w: Wiring):
    w.builder.Connect(w.mpc_u, w.plant_u)
    return w.mpc_u


def _wire_da(w: Wiring):
    from pydrake.systems.primitives import Demultiplexer, LogVectorOutput

    from .closed_loop import ndob_params_for
    from .systems.ndob_system import NdobSystem

    b, dtp = w.builder, w.scenario.plant_dt
    ndob = b.AddNamedSystem("ndob", NdobSystem(w.params, ndob_params_for(w.scenario, w.params, "da-mpc"),
                                               offset=0.25 * dtp))
    b.Connect(w.measured, ndob.GetInputPort("plant_state"))
    # The NDOB needs the input actually applied over its last step: after the latency, and with a
    # rotor lag the rotors' thrust, as a vehicle measures it from its ESCs' rotor-speed telemetry
    # (thrust = c_f omega^2). The MPC still plans with instantaneous thrust.
    b.Connect(w.mpc_u if w.thrust is None else w.thrust, ndob.GetInputPort("applied_input"))
    # x_n and d_hat from the observer's state port through a Drake Demultiplexer (C++): the same
    # numbers as the NDOB's nominal_state / disturbance_estimate ports without a Python call per MPC tick
    split = b.AddNamedSystem("ndob_split", Demultiplexer([13, 6]))
    b.Connect(ndob.GetOutputPort("observer_state"), split.get_input_port(0))
    b.Connect(split.get_output_port(0), w.mpc.GetInputPort("nominal_state"))
    b.Connect(split.get_output_port(1), w.mpc.GetInputPort("disturbance_estimate"))
    b.Connect(w.mpc_u, w.plant_u)
    # one log of the observer's state [x_n, d_hat] (a state port, no Python at 1 kHz);
    # closed_loop.collect_logs splits it into x_nominal and d_hat_world
    w.logs["ndob_state"] = LogVectorOutput(ndob.GetOutputPort("observer_state"), b, dtp)
    return w.mpc_u


def _wire_l1(w: Wiring):
    from .systems.l1_system import L1AugmentationSystem

    b, dtp = w.builder, w.scenario.plant_dt
    l1 = b.AddNamedSystem("l1", L1AugmentationSystem(w.params, w.config.l1_params(), initial_state=w.x0,
                                                     offset=0.75 * dtp))
    b.Connect(w.measured, l1.GetInputPort("plant_state"))
    b.Connect(w.mpc_u, l1.GetInputPort("mpc_input"))
    b.Connect(l1.GetOutputPort("rotor_thrust"), w.plant_u)
    return l1.GetOutputPort("rotor_thrust")


@dataclass(frozen=True)
class ControllerEntry:
    name: str
    mpc_mode: str  # core.control.mpc.MODES: "vanilla" (Problem 1) | "da" (Problem 2)
    tightened: bool  # obstacles tightened by the eq. 45 radius (and the bound logged)
    wire: Callable[[Wiring], object]  # adds the controller's systems; returns the applied-input port
    summary: str


REGISTRY = {e.name: e for e in (
    ControllerEntry("vanilla-mpc", "vanilla", False, _wire_vanilla, "MPC of Problem 1, no disturbance model"),
    ControllerEntry("l1-nmpc", "vanilla", False, _wire_l1, "vanilla MPC + L1 adaptive augmentation"),
    ControllerEntry("da-mpc", "da", True, _wire_da, "NDOB + MPC of Problem 2 (eq. 37), eq. 45 tightening"),
)}
NAMES = tuple(REGISTRY)  # in plotting order


def get(name: str) -> ControllerEntry:
    """The registry entry of ``name``; ValueError listing the known names otherwise."""
    try:
        return REGISTRY[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(NAMES)})") from None


def check_names(names) -> tuple:
    """Names (a list, or one comma-separated string) as a tuple without repeats, each known."""
    if isinstance(names, str):
        names = [c for c in names.split(",") if c]
    out = []
    for c in names:
        get(c)
        if c not in out:
            out.append(c)
    if not out:
        raise ValueError("no controller given")
    return tuple(out)
