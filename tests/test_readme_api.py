"""The README's "Python API" example runs as written (extracted from README.md)."""
import re
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def _api_example() -> str:
    text = README.read_text()
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, f"expected one python block in the Python API section, got {len(blocks)}"
    return blocks[0]


def test_readme_api_example_runs_and_logs_metrics():
    code = _api_example()
    assert len(code.strip().splitlines()) <= 20, "the example should stay about 15 lines"
    ns = {}
    exec(compile(code, "README.md:Python API", "exec"), ns)  # noqa: S102 - our own README
    log, metrics, sc = ns["log"], ns["metrics"], ns["scenario"]
    assert log["x_real"].shape == (int(round(sc.duration / sc.plant_dt)) + 1, 13), log["x_real"].shape
    assert metrics["samples"] == log["x_real"].shape[0]
    assert 0.0 <= metrics["position_rmse_m"]["norm"] < 0.5, metrics["position_rmse_m"]
    assert metrics["min_obstacle_clearance_m"] is not None and metrics["min_obstacle_clearance_m"] > 0.0
    assert ns["loop"].diagram.HasSubsystemNamed("ndob"), "da-mpc wires the NDOB"
