"""The package's imports go one way: tools, paper → ros → bag → sim → model (README "Layout")."""
import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "ftrm_ros"
#: What each subpackage may import from ftrm_ros (besides itself), and whether it may import ROS.
ALLOWED = {
    "model": (set(), False),
    "validation": ({"model"}, False),
    "sim": ({"model"}, False),
    "bag": ({"model", "sim"}, True),
    "ros": ({"model", "sim", "bag"}, True),
    "tools": ({"model", "sim", "bag", "ros", "validation"}, True),
    "paper": ({"model", "sim", "tools"}, False),
}
ROS_MODULES = ("rclpy", "rosidl_runtime_py", "builtin_interfaces", "std_msgs", "geometry_msgs", "sensor_msgs")


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports (absolute names; relative ones resolved against the package)."""
    tree = ast.parse(path.read_text())
    package = ["ftrm_ros", *path.relative_to(PACKAGE).parts[:-1]]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            found.add(".".join([*base, node.module] if node.module else base))
    return found


def layer_violations(subpackage: str) -> list[str]:
    allowed, ros_ok = ALLOWED[subpackage]
    bad = []
    for path in sorted((PACKAGE / subpackage).rglob("*.py")):
        for name in sorted(imports_of(path)):
            parts = name.split(".")
            if parts[0] == "ftrm_ros" and len(parts) > 1 and parts[1] not in (subpackage, *allowed):
                bad.append(f"{path.relative_to(PACKAGE)} imports {name}")
            if not ros_ok and parts[0] in ROS_MODULES:
                bad.append(f"{path.relative_to(PACKAGE)} imports ROS ({name})")
    return bad


@pytest.mark.parametrize("subpackage", sorted(ALLOWED))
def test_imports_go_one_way(subpackage):
    assert (PACKAGE / subpackage / "__init__.py").exists()
    assert layer_violations(subpackage) == []


def test_every_subpackage_is_in_the_table():
    found = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert found == set(ALLOWED)


def test_the_check_sees_a_relative_import_upwards(tmp_path, monkeypatch):
    fake = tmp_path / "ftrm_ros" / "model"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "bad.py").write_text("from ..ros import node\nimport rclpy\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", tmp_path / "ftrm_ros")
    assert sorted(layer_violations("model")) == ["model/bad.py imports ROS (rclpy)", "model/bad.py imports ftrm_ros.ros"]
