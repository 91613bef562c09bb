"""Regenerate the Graphviz files of docs/architecture.md from the Diagram itself.

    python docs/architecture_graph.py      # writes docs/architecture_*.dot (and .svg if `dot` is installed)
"""
import shutil
import subprocess
from pathlib import Path

from dampc_drake import builtin_scenarios
from dampc_drake.closed_loop import build_diagram
from dampc_drake.realism import REALISTIC

HERE = Path(__file__).resolve().parent


def main():
    s = builtin_scenarios.get("scenario3").fast()
    for stem, scen in (("architecture_da-mpc", s), ("architecture_da-mpc_realistic", s.replace(realism=REALISTIC))):
        path = HERE / f"{stem}.dot"
        path.write_text(build_diagram(scen, "da-mpc").diagram.GetGraphvizString(max_depth=1))
        if shutil.which("dot"):
            subprocess.run(["dot", "-Tsvg", str(path), "-o", str(path.with_suffix(".svg"))], check=True)


if __name__ == "__main__":
    main()
