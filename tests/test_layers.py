"""Packages by layer: what each layer may import, read from every module's import lines.

- services.common, the shared runtime: only itself;
- robot nodes (every other services/<name>/ that runs on the robot): common and themselves;
- services.referee, the simulator: common, the robot nodes (the board emulator speaks the
  ultrasonic node's serial protocol) and operations (a real-time run starts the stack as the
  systemd units do), never tools;
- services.ops, operations: common, and the referee's scenario files (the monitor draws a
  simulated room);
- services.tools: anything.
"""

import ast
from pathlib import Path

import pytest

SERVICES = Path(__file__).resolve().parents[1] / "services"
LAYERS = {"common", "referee", "ops", "tools"}
ROBOT_NODES = sorted(
    p.name for p in SERVICES.iterdir() if (p / "__init__.py").exists() and p.name not in LAYERS
)


def imported_packages(path: Path) -> set[str]:
    """The services.<package> names a module imports (absolute imports only)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found |= {n.split(".")[1] for n in names if n.startswith("services.") and "." in n}
    return found


def allowed(package: str) -> set[str]:
    if package == "common":
        return {"common"}
    if package == "referee":
        return {"common", "referee", "ops", *ROBOT_NODES}
    if package == "ops":
        return {"common", "ops", "referee"}
    if package == "tools":
        return {"common", "tools", "referee", "ops", *ROBOT_NODES}
    return {"common", package}


def broken_rules(package: str) -> list[str]:
    out = []
    for path in sorted((SERVICES / package).rglob("*.py")):
        for target in sorted(imported_packages(path) - allowed(package)):
            out.append(f"{path.relative_to(SERVICES.parent)} imports services.{target}")
    return out


def test_the_robot_nodes_are_found():
    assert {"airmt", "kinect", "ultrasonic", "locker", "decider", "statemachine"} <= set(
        ROBOT_NODES
    )


@pytest.mark.parametrize("package", sorted(LAYERS) + ROBOT_NODES)
def test_each_layer_imports_only_what_it_may(package):
    assert broken_rules(package) == []


def test_the_rule_catches_a_robot_node_importing_the_simulator(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("from services.referee.world import World\nimport services.common.bus\n")
    assert imported_packages(module) == {"referee", "common"}
    assert "referee" not in allowed("decider")
