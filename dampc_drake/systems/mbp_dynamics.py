"""Adapter: a Drake ``MultibodyPlant`` as the ``dynamics`` interface of
:class:`dampc_drake.core.estimation.ndob_generic.EulerLagrangeNdob`.

* ``M(q)``: ``CalcMassMatrix``;
* ``bias(q, v)`` = C(q, v) v + g(q) = ``CalcBiasTerm`` - ``CalcGravityGeneralizedForces`` (Drake's
  tau_g sits on the right of M v_dot + C v = tau_g + tau; eq. 8 has g(q) = -tau_g on the left);
* ``B``: ``MakeActuationMatrix()`` (nv x nu);
* ``nq``, ``nv``.

The plant context is scratch: positions/velocities are written into it before every evaluation, so
nothing is carried between calls. Only q and v are set; any other context data (parameters, inputs)
stay as given.
"""
from __future__ import annotations

import numpy as np


class MultibodyDynamics:
    """``MultibodyDynamics(plant, plant_context=None)``; plant must be finalized."""

    def __init__(self, plant, plant_context=None):
        if not plant.is_finalized():
            raise ValueError("MultibodyDynamics needs a finalized MultibodyPlant")
        self.plant = plant
        self.context = plant.CreateDefaultContext() if plant_context is None else plant_context
        self.nq = plant.num_positions()
        self.nv = plant.num_velocities()
        self.B = np.array(plant.MakeActuationMatrix(), dtype=float)

    def M(self, q) -> np.ndarray:
        self.plant.SetPositions(self.context, np.asarray(q, dtype=float))
        return self.plant.CalcMassMatrix(self.context)

    def bias(self, q, v) -> np.ndarray:
        self.plant.SetPositions(self.context, np.asarray(q, dtype=float))
        self.plant.SetVelocities(self.context, np.asarray(v, dtype=float))
        return (self.plant.CalcBiasTerm(self.context)
                - self.plant.CalcGravityGeneralizedForces(self.context))
