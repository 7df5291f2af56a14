"""Build script of the skewed_imu_fdi ament_python package (colcon uses this file)."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "skewed_imu_fdi"


def config_data_files() -> list[tuple[str, list[str]]]:
    """Every config/**/*.yaml to share/skewed_imu_fdi/config, keeping sub-folders."""
    by_dir: dict[str, list[str]] = {}
    for path in sorted(glob("config/**/*.yaml", recursive=True)):
        by_dir.setdefault(os.path.dirname(path), []).append(path)
    return [(os.path.join("share", PACKAGE_NAME, d), files) for d, files in by_dir.items()]


setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        *config_data_files(),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="skewed_imu_fdi developers",
    maintainer_email="skewed_imu_fdi@users.noreply.github.com",
    description="Fault detection, isolation and reconfiguration for redundant skewed gyro arrays.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "simulate = skewed_imu_fdi.cli.simulate:main",
            "replay = skewed_imu_fdi.cli.replay:main",
            "simulator_node = skewed_imu_fdi.nodes.simulator_node:main",
            "fdi_node = skewed_imu_fdi.nodes.fdi_node:main",
            "record = skewed_imu_fdi.nodes.record:main",
            "evaluate = skewed_imu_fdi.cli.evaluate:main",
            "plot = skewed_imu_fdi.cli.plot:main",
        ],
    },
)
