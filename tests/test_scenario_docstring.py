"""The scenario-file example in ``dampc_drake/scenario.py``'s module docstring loads and validates."""
import textwrap

from dampc_drake import scenario as scenario_module
from dampc_drake.scenario import Scenario, load_scenario_file


def _example() -> str:
    doc = scenario_module.__doc__
    block = doc.split("::\n", 1)[1]
    lines = []
    for line in block.splitlines()[1:]:
        if line.strip() and not line.startswith("    "):
            break
        lines.append(line)
    return textwrap.dedent("\n".join(lines))


def test_docstring_example_loads(tmp_path):
    text = _example()
    assert "name: my_line" in text and "plant_mismatch" in text, text
    path = tmp_path / "example.yaml"
    path.write_text(text)
    s = load_scenario_file(path)
    assert s.name == "my_line" and s.controllers == ("vanilla-mpc", "da-mpc")
    assert len(s.obstacles) == 1 and s.obstacles[0].radius == 0.4
    assert s.plant_mismatch.mass == 2.4 and s.plant_mismatch.delay_steps(s.plant_dt) == 2
    assert Scenario.from_dict(s.to_dict()) == s, "round trip"
