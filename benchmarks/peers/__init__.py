"""One adapter per solver that ``benchmarks/solver.py`` runs, behind the ``Peer`` protocol of
``benchmarks/peers/base.py``: ``ours`` (IP-DDP), ``ipopt`` (CasADi + IPOPT), ``crocoddyl``
(BoxFDDP) and ``csqp`` (mim-solvers). Each module imports its solver package lazily, inside the
adapter, so ``--only ours`` runs without the others installed."""
from __future__ import annotations

from .base import Peer, Solve
from .crocoddyl import Crocoddyl
from .csqp import Csqp
from .ipopt import Ipopt
from .ours import Ours

PEERS = {cls.name: cls for cls in (Ours, Ipopt, Crocoddyl, Csqp)}

__all__ = ["PEERS", "Peer", "Solve", "Ours", "Ipopt", "Crocoddyl", "Csqp"]
