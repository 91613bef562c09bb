"""Built-in generic-robot scenarios (vanilla MPC against DA-MPC): balance at the upright under a
constant or a sinusoidal unmatched disturbance. Channel 0 of each robot (``robots/catalog.py``) is
driven by component 0 of the disturbance profile: the cart-pole's push at the pole tip [N], the
acrobot's torque at the passive shoulder [N m]. p0 and the position reference are unused."""
from __future__ import annotations

import math

from dampc_drake.core import profiles
from dampc_drake.scenario import Scenario

_REF = profiles.PiecewiseConstantReference(times=(0.0,), positions=((0.0, 0.0, 0.0),))


def _const(a):
    return profiles.PiecewiseConstantWrench(times=(0.0, 1.0), wrenches=((0.0,) * 6, (a, 0.0, 0.0, 0.0, 0.0, 0.0)))


def _sine(a, w):
    return profiles.SinusoidalWrench(offset=(0.0,) * 6, amplitude=(a, 0.0, 0.0, 0.0, 0.0, 0.0), omega=(w,) * 6,
                                     phase=(0.0,) * 6)


def _scenario(name, robot, text, dist, interval):
    return Scenario(name=name, description=text, duration=4.0, p0=(0.0, 0.0, 0.0), reference=_REF, disturbance=dist,
                    controllers=("vanilla-mpc", "da-mpc"), disturbance_intervals=(interval,), mpc_dt=0.01,
                    horizon_dt=0.04, horizon_steps=25, robot=robot)


ROBOT_SCENARIOS = {s.name: s for s in (
    _scenario("cart_pole_constant", "cart_pole", "Cart-pole balancing upright; 0.2 N push at the pole tip "
              "(unmatched) from t = 1 s.", _const(0.2), (1.0, 4.0, "0.2 N at the tip")),
    _scenario("cart_pole_sine", "cart_pole", "Cart-pole balancing upright; 0.2 sin(2 t) N push at the pole tip.",
              _sine(0.2, 2.0), (0.0, 4.0, "0.2 sin(2t) N")),
    _scenario("acrobot_constant", "acrobot", "Acrobot balancing upright; 0.5 N m at the passive shoulder from "
              "t = 1 s.", _const(0.5), (1.0, 4.0, "0.5 N m at the shoulder")),
    _scenario("acrobot_sine", "acrobot", "Acrobot balancing upright; 0.5 sin(2 t) N m at the passive shoulder.",
              _sine(0.5, 2.0), (0.0, 4.0, "0.5 sin(2t) N m")),
)}
