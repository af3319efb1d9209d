"""The package is installed the way ROS tools find it (ament index, share/, lib/)."""
import os
from pathlib import Path

import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory


def test_ament_index_finds_package():
    share = Path(get_package_share_directory("ftrm_ros"))
    assert (share / "package.xml").is_file()
    assert (share / "config" / "ftrm.yaml").is_file()


def test_default_params_file_is_ros2_params_format():
    share = Path(get_package_share_directory("ftrm_ros"))
    data = yaml.safe_load((share / "config" / "ftrm.yaml").read_text())
    params = data["/**"]["ros__parameters"]
    assert params["beam"]["length"] == 0.575
    assert params["disturbance"]["frequency"] == 15.0


def test_executables_are_where_ros2_run_looks():
    lib = Path(get_package_prefix("ftrm_ros")) / "lib" / "ftrm_ros"
    for name in ["sim", "replay", "report", "figures", "sweep"]:
        exe = lib / name
        assert exe.is_file(), exe
        assert os.access(exe, os.X_OK), exe


def _flatten(tree, prefix=""):
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def test_params_file_holds_exactly_the_declared_defaults():
    from ftrm_ros.sim.parameters import defaults
    share = Path(get_package_share_directory("ftrm_ros"))
    params = yaml.safe_load((share / "config" / "ftrm.yaml").read_text())["/**"]["ros__parameters"]
    assert _flatten(params) == defaults()


def test_readme_documents_every_parameter_and_topic():
    from ftrm_ros.sim.parameters import SPECS
    readme = (Path(__file__).parents[2] / "README.md").read_text()
    for spec in SPECS:
        assert f"`{spec.name}`" in readme, spec.name
    for topic in ("tip/deflection", "tip/position", "joint_states", "modes", "stability/margins", "/diagnostics",
                  "beam/marker", "/clock", "stage/setpoint", "stage/trajectory", "reset", "pause"):
        assert f"`{topic}`" in readme, topic
