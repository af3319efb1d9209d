"""ament_python package definition for ftrm_ros (colcon build and pip install alike)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ftrm_ros"
EXECUTABLES = {
    "sim": "ftrm_ros.tools.sim:main",
    "replay": "ftrm_ros.tools.replay:main",
    "report": "ftrm_ros.tools.report:main",
    "figures": "ftrm_ros.paper.figures:main",
    "sweep": "ftrm_ros.tools.sweep:main",
    "info": "ftrm_ros.tools.info:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "bench"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml") + glob("config/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="ftrm_ros developers",
    maintainer_email="ftrm_ros@example.org",
    description="Real-time simulator of a flexible translating robot manipulator (FTRM).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()],
    },
)
