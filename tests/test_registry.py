"""Controller registry and scenario data for the vehicle and the gains (dampc_drake/controllers.py,
the ``vehicle`` and long-form ``controllers`` fields of dampc_drake/scenario.py)."""
import pytest

from dampc_drake import builtin_scenarios, controllers, schema
from dampc_drake.closed_loop import build_diagram, eq45_bound, mpc_settings_for, ndob_params_for
from dampc_drake.core.control.mpc import MPC_WEIGHTS
from dampc_drake.runner import check_controllers
from dampc_drake.scenario import Obstacle, Scenario


def _long_form(**settings):
    d = builtin_scenarios.SCENARIO3.to_dict()
    d.pop("controller_settings")
    d["controllers"] = settings
    return d


def test_registry_is_the_one_list_of_names():
    assert controllers.NAMES == schema.CONTROLLER_NAMES == ("vanilla-mpc", "l1-nmpc", "da-mpc")
    assert check_controllers(builtin_scenarios.SCENARIO1, "da-mpc,vanilla-mpc") == ("da-mpc", "vanilla-mpc")
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        check_controllers(builtin_scenarios.SCENARIO1, ["pid"])


def test_each_entry_wires_its_systems():
    s = builtin_scenarios.SCENARIO3.fast()
    names = {c: {build_diagram(s, c).diagram.HasSubsystemNamed(n) for n in ("ndob",)} for c in controllers.NAMES}
    assert names == {"vanilla-mpc": {False}, "l1-nmpc": {False}, "da-mpc": {True}}
    assert build_diagram(s, "l1-nmpc").diagram.HasSubsystemNamed("l1")
    assert mpc_settings_for(s, "da-mpc", s.vehicle).tightening > 0.0
    assert mpc_settings_for(s, "vanilla-mpc", s.vehicle).tightening == 0.0


def test_long_form_sets_weights_solver_and_observer_gains():
    s = Scenario.from_dict(_long_form(**{"vanilla-mpc": None, "da-mpc": {
        "mpc": {"weights": {"Wp": [20, 20, 20]}, "max_iter": 30}, "ndob": {"kp": 2.0}}}))
    assert s.controllers == ("vanilla-mpc", "da-mpc")
    da, va = mpc_settings_for(s, "da-mpc", s.vehicle), mpc_settings_for(s, "vanilla-mpc", s.vehicle)
    assert da.weights.Wp == (20.0, 20.0, 20.0) and da.weights.Wv == MPC_WEIGHTS.Wv and da.max_iter == 30
    assert va.weights == MPC_WEIGHTS and va.max_iter == 20
    assert ndob_params_for(s).kp == 2.0 and ndob_params_for(builtin_scenarios.SCENARIO3).kp == 3.0
    # the eq. 45 radius depends on the observer gains it is built from
    assert eq45_bound(s, s.vehicle) != eq45_bound(builtin_scenarios.SCENARIO3, s.vehicle)
    assert Scenario.from_dict(s.to_dict()) == s, "long form round-trips"


def test_long_form_sets_the_opt_in_recovery_options():
    """``warm_start`` and ``fallback_filter`` (``core.control.mpc``, opt-in) from scenario data."""
    s = Scenario.from_dict(_long_form(**{"vanilla-mpc": {"mpc": {"warm_start": "feedback", "fallback_filter": True}},
                                         "da-mpc": None}))
    va, da = mpc_settings_for(s, "vanilla-mpc", s.vehicle), mpc_settings_for(s, "da-mpc", s.vehicle)
    assert (va.warm_start, va.fallback_filter) == ("feedback", True)
    assert (da.warm_start, da.fallback_filter) == ("shift", False)
    assert Scenario.from_dict(s.to_dict()) == s


@pytest.mark.parametrize("settings, message", [
    ({"da-mpc": {"mpc": {"tol": "x"}}}, "scenario.controller_settings.da-mpc.mpc.tol: must be a number"),
    ({"da-mpc": {"ndob": {"K": [1, 2]}}}, "ndob.K"),
    ({"da-mpc": {"gains": {}}}, "unknown field 'gains'"),
    ({"da-mpc": {"mpc": {"warm_start": "rollout"}}}, "scenario.controller_settings.da-mpc.mpc.warm_start"),
    ({"l1-nmpc": {"l1": {"cutoff_thrust": 5000.0}}}, "Nyquist"),
    ({"pid": {}}, "must be one of"),
])
def test_long_form_errors_are_one_line(settings, message):
    with pytest.raises(ValueError, match=message) as exc:
        Scenario.from_dict(_long_form(**settings))
    assert "\n" not in str(exc.value)


def test_vehicle_block_is_the_nominal_model_everywhere():
    d = builtin_scenarios.SCENARIO3.to_dict()
    d["vehicle"] = {"mass": 2.5, "prop_radius": 0.1}
    s = Scenario.from_dict(d)
    assert s.vehicle.mass == 2.5 and s.vehicle.inertia == builtin_scenarios.SCENARIO3.vehicle.inertia
    assert s.resolved_vehicle_radius() == pytest.approx(0.226274 + 0.1, abs=1e-6)
    loop = build_diagram(s.fast(), "da-mpc")
    for name in ("mpc", "ndob"):
        sysm = loop.diagram.GetSubsystemByName(name)
        P = sysm.controller.params if name == "mpc" else sysm.observer.params
        assert P.mass == 2.5, f"{name} uses mass {P.mass}"
    with pytest.raises(ValueError, match=r"scenario\.vehicle\.mass: must be > 0"):
        Scenario.from_dict({**d, "vehicle": {"mass": -1.0}})
    with pytest.raises(ValueError, match=r"scenario\.vehicle: unknown field 'masss'"):
        Scenario.from_dict({**d, "vehicle": {"masss": 1.0}})


def test_obstacle_is_an_obstacle_constraint():
    from dampc_drake.core.solver.ocp import ObstacleConstraint

    o = Obstacle("sphere", (1.0, 0.0, 2.0), 0.4)
    assert isinstance(o, ObstacleConstraint) and o.margin == 0.0
    c = o.constraint(0.3)
    assert type(c) is ObstacleConstraint and c.radius == pytest.approx(0.7) and c.center == o.center
    with pytest.raises(ValueError, match="margin"):
        Obstacle("sphere", (1.0, 0.0, 2.0), 0.4, 0.1)
