"""ament_python package: `colcon build` on a ROS 2 Jazzy install, or `pip install .` into a venv.

Both give the ROS layout under the install prefix: the ament resource marker,
share/puma_uncertainty/{package.xml,config,urdf,launch} and executables in
lib/puma_uncertainty (what `ros2 run` searches).  Wheels ignore setup.cfg's
script directories, so the executables of lib/puma_uncertainty are small
wrapper scripts from scripts/ installed as data files (they keep their run bit);
the same entry points are also console scripts on PATH.
"""
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "puma_uncertainty"
HERE = Path(__file__).parent

# executable name -> "module:function"; scripts/<name> wraps the same function.
EXECUTABLES = {
    "puma_sim": "puma_uncertainty.nodes.puma_sim:main",
    "uncertainty_estimator": "puma_uncertainty.nodes.uncertainty_estimator:main",
    "planner": "puma_uncertainty.nodes.planner:main",
    "recorder": "puma_uncertainty.nodes.recorder:main",
    "puma_uncertainty": "puma_uncertainty.cli:main",
}


def _files(folder: str) -> list[str]:
    return sorted(str(p.relative_to(HERE)) for p in (HERE / folder).glob("*") if p.is_file())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    python_requires=">=3.10",
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", _files("config")),
        (f"share/{PACKAGE}/config/campaigns", _files("config/campaigns")),
        (f"share/{PACKAGE}/urdf", _files("urdf")),
        (f"share/{PACKAGE}/launch", _files("launch")),
        (f"lib/{PACKAGE}", [f"scripts/{name}" for name in EXECUTABLES]),
    ],
    # What the package imports at run time, beside ROS 2 (rclpy and the message packages come from
    # the ROS install or its PyPI wheels, package.xml); pinned in requirements.txt, tests' in -dev.
    install_requires=["numpy", "scipy", "matplotlib", "pybullet", "pyyaml", "rosbags", "tqdm", "shapely",
                      "example-robot-data", "dask[distributed]", "markdown-it-py"],
    zip_safe=False,
    maintainer="puma_uncertainty developers",
    maintainer_email="puma_uncertainty@example.org",
    description="SDE uncertainty models, estimation and success-probability planning for a simulated PUMA-560",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name}={target}" for name, target in EXECUTABLES.items()]
        + ["puma-uncertainty=puma_uncertainty.cli:main"],
    },
)
