"""A kernel's machine code does not depend on which kernels numba compiled before it.

Two numba behaviours made the solver's rounding depend on the compile order, and so on the numba
cache's history (a cached kernel keeps the code of the process that compiled it):

* a kernel whose decorator does not set ``fastmath`` inherits the flags of the kernel that
  compiles it first (numba's ``ConfigStack``), and that specialisation, keyed by its argument
  types only, is then reused by every later caller: ``core/model/lie.py``'s ``quat_log`` compiled
  for ``lie.state_difference`` (``metrics.py``, no fastmath) lost the fastmath flags it has when
  ``ipddp_kernels.quad_forward`` compiles it;
* ``x ** 2`` compiles to a numba-internal subroutine cached by its types only, shared between
  fastmath and plain kernels: the first kernel compiled decides for all later ones.

So every quadrotor-side kernel states its ``fastmath`` flags and squares by a product
(``dampc_drake/core``); since performance round four the flags are none (``FASTMATH = False``,
strict IEEE, ``core/model/params.py``), which removes the dependence whatever the order. These tests check both rules in the source and, in two fresh processes
with opposite compile orders, that the fastmath solver kernel ``quad_cost`` gets the same
floating-point instructions and the same result.
"""
from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# core/model/generic_model.py: the generated robot kernels' templates, plain njit (their cache key covers
# the sources of the lie.py / params.py helpers they call, generic_model.cached_kernels)
CORE = [p for p in sorted((ROOT / "dampc_drake" / "core").rglob("*.py")) if p.name != "generic_model.py"]


def _njit_functions(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.FunctionDef):
            for d in node.decorator_list:
                if isinstance(d, ast.Call) and getattr(d.func, "id", None) == "njit":
                    yield node, d


def test_every_core_kernel_states_its_fastmath_flags():
    missing = [f"{p.relative_to(ROOT)}:{fn.lineno} {fn.name}" for p in CORE for fn, d in _njit_functions(p)
               if "fastmath" not in {k.arg for k in d.keywords}]
    assert not missing, missing


def test_no_integer_power_in_core_kernels():
    found = [f"{p.relative_to(ROOT)}:{node.lineno} {fn.name}" for p in CORE for fn, _ in _njit_functions(p)
             for node in ast.walk(fn)
             if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow)
             and isinstance(node.right, ast.Constant) and isinstance(node.right.value, int)]
    assert not found, found


_PROBE = r"""
import json, re, sys
from collections import Counter
import numpy as np
from dampc_drake.core.model import lie
from dampc_drake.core.solver import ipddp_kernels as kern
if sys.argv[1] == "plain-first":  # kernels without fastmath that use quat_log and squares, compiled first
    x = np.zeros(13); x[3] = 1.0
    lie.state_difference(x, x.copy())
    lie.quat_exp(np.full(3, 0.1))
N = 5
rng = np.random.default_rng(1)
X = rng.standard_normal((N + 1, 13)); X[:, 3:7] /= np.linalg.norm(X[:, 3:7], axis=1)[:, None]
U = rng.standard_normal((N, 4))
J = kern.quad_cost(X, U, rng.standard_normal((N + 1, 3)), rng.standard_normal((N + 1, 3)),
                   rng.standard_normal((N, 4)), np.abs(rng.standard_normal((7, 4))), 0.02)
ir = kern.quad_cost.inspect_llvm(kern.quad_cost.signatures[0])
ops = Counter(m.group(0) for m in re.finditer(r"= (fmul|fadd|fsub|fdiv)[a-z ]* double", ir))
print(json.dumps({"J": J.hex(), "ops": sorted(ops.items())}))
"""


def _probe(order, tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / order), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", _PROBE, order], env=env, capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_quad_cost_code_does_not_depend_on_the_compile_order(tmp_path):
    first = _probe("solver-first", tmp_path)
    after_plain = _probe("plain-first", tmp_path)
    assert after_plain["ops"] == first["ops"]  # same floating-point instructions and flags
    assert after_plain["J"] == first["J"]
    from dampc_drake.core.model.params import FASTMATH

    flagged = any(re.search(r"(fmul|fadd|fsub|fdiv) (reassoc|contract|nsz|arcp|afn|fast)", op) for op, _ in first["ops"])
    # the probe reads the instructions' flags: strict IEEE (FASTMATH False, core/model/params.py) gives
    # none; with fast-math kernels it would see them in both orders
    assert flagged == bool(FASTMATH), first["ops"]
    assert first["ops"], "the probe found no floating-point instructions"


def test_generated_robot_kernels_are_keyed_by_their_callees_sources(monkeypatch):
    """A generated robot kernel module (``core.model.generic_model.cached_kernels``) is named by a
    hash that covers the lie.py / params.py helpers its kernels call: numba alone would keep a
    cached caller whose callee's file changed (e.g. old fast-math machine code after the strict-IEEE
    change)."""
    from dampc_drake.core.model import generic_model as gm

    deps = gm._dependency_sources()
    assert "def quat_log" in deps and "FASTMATH" in deps  # lie.py and params.py are in it
    name = gm._kernel_module_name("body")
    assert name == gm._kernel_module_name("body") and name != gm._kernel_module_name("other body")
    monkeypatch.setattr(gm, "_dependency_sources", lambda: deps.replace("def quat_log", "def quat_log "))
    assert gm._kernel_module_name("body") != name  # a change in a callee's file renames the module
