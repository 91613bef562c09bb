"""The package's shape: the numeric core never imports Drake or matplotlib; only plotting.py
imports matplotlib; mujoco only in core/model/mjcf.py (and the plant system)."""
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import dampc_drake.core

PKG = Path(dampc_drake.core.__file__).parent.parent


def test_core_imports_neither_drake_nor_matplotlib():
    mods = [m.name for m in pkgutil.walk_packages(dampc_drake.core.__path__, "dampc_drake.core.")]
    assert len(mods) >= 20, mods
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods)
            + "print([k for k in ('pydrake', 'matplotlib') if k in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"core pulled in: {out.stdout} {out.stderr}"


def _importers(name):
    pat = re.compile(rf"^\s*(import|from)\s+{name}\b", re.M)
    return sorted(str(p.relative_to(PKG)) for p in PKG.rglob("*.py") if pat.search(p.read_text()))


def test_only_plotting_imports_matplotlib():
    assert _importers("matplotlib") == ["plotting.py"]


def test_mujoco_only_in_mjcf_and_plant():
    assert set(_importers("mujoco")) <= {"core/model/mjcf.py", "systems/mujoco_plant.py"}, _importers("mujoco")


def _loaded_after_import(module: str, watch=("mujoco", "pydrake", "matplotlib", "matplotlib.pyplot")) -> list:
    """The ``watch`` packages in sys.modules after importing ``module`` alone (transitively)."""
    code = f"import sys\nimport {module}\nprint([k for k in {tuple(watch)!r} if k in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return eval(out.stdout.strip())  # noqa: S307 - our own printed list


def test_drake_plant_reaches_no_mujoco_transitively():
    """The Drake reference plant is an independent check of the MuJoCo one: nothing it imports,
    directly or through helpers (state maps, validation), may pull in mujoco."""
    loaded = _loaded_after_import("dampc_drake.systems.drake_plant")
    assert "pydrake" in loaded, "the check must see the imports (pydrake expected)"
    assert "mujoco" not in loaded, f"dampc_drake.systems.drake_plant pulled in mujoco: {loaded}"


def test_mujoco_plant_does_load_mujoco():
    """The probe above can fail: the MuJoCo plant's import does load mujoco."""
    assert "mujoco" in _loaded_after_import("dampc_drake.systems.mujoco_plant")


def test_validation_layer_reaches_neither_drake_nor_mujoco():
    """Scenario validation (schema, scenario, controller registry) imports no simulator."""
    for mod in ("dampc_drake.schema", "dampc_drake.scenario", "dampc_drake.controllers",
                "dampc_drake.builtin_scenarios"):
        loaded = _loaded_after_import(mod)
        assert not {"mujoco", "pydrake", "matplotlib"} & set(loaded), f"{mod} pulled in {loaded}"


def test_plotting_sets_no_backend_at_import():
    """Importing plotting neither imports pyplot nor picks a backend (figures are built from
    ``matplotlib.figure.Figure``)."""
    assert "matplotlib.pyplot" not in _loaded_after_import("dampc_drake.plotting")
    assert "matplotlib.use(" not in (PKG / "plotting.py").read_text()


def test_controller_names_written_once():
    """The controller names live in the registry only: no other module spells the tuple."""
    pat = re.compile(r"""\(\s*["']vanilla-mpc["']\s*,\s*["']l1-nmpc["']""")
    hits = sorted(str(p.relative_to(PKG)) for p in PKG.rglob("*.py") if pat.search(p.read_text()))
    assert hits == [], hits


def test_no_hidden_vehicle_default():
    """No module falls back to a default vehicle of its own (``params or QuadrotorParams()``)."""
    pat = re.compile(r"or QuadrotorParams\(\)")
    hits = sorted(str(p.relative_to(PKG)) for p in PKG.rglob("*.py") if pat.search(p.read_text()))
    assert hits == [], hits


def test_core_is_grouped_by_concern():
    """``core/`` holds subpackages named for what they hold, and no flat solver/model modules."""
    subs = {m.name for m in pkgutil.iter_modules(dampc_drake.core.__path__) if m.ispkg}
    assert {"model", "solver", "estimation", "control", "profiles"} <= subs, subs
    flat = {m.name for m in pkgutil.iter_modules(dampc_drake.core.__path__) if not m.ispkg}
    assert flat <= {"bounds", "validation"}, flat


def test_sources_cite_no_file_outside_the_repository():
    """Docstrings and comments of the package and the benchmarks cite the paper or files of this
    repository; the project's specification and reference notes are not part of it."""
    pat = re.compile(r"\b(SPEC|REFERENCES)\.md\b")
    roots = (PKG, PKG.parent / "benchmarks")
    hits = sorted(str(p.relative_to(PKG.parent)) for r in roots for p in r.rglob("*") if p.suffix in (".py", ".md")
                  and pat.search(p.read_text(errors="replace")))
    assert hits == [], hits


def test_no_kernel_is_compiled_with_fast_math():
    """Strict IEEE arithmetic in every compiled kernel (core/model/params.py, FASTMATH): with
    fast-math flags a kernel's rounding depended on what its process had compiled before (README,
    "Numba's cache"), so results depended on the numba cache's history."""
    import importlib

    from numba.core.registry import CPUDispatcher

    names = [m.name for m in pkgutil.walk_packages([str(PKG)], "dampc_drake.")
             if not m.name.startswith(("dampc_drake.systems", "dampc_drake.plotting"))]
    kernels, fast = 0, []
    for name in names:
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.__module__ == name:
                kernels += 1
                flags = obj.targetoptions.get("fastmath")
                if flags:
                    fast.append(f"{name}.{attr}: fastmath={flags!r}")
    assert kernels >= 60, kernels  # the walk found the kernels
    assert fast == []
