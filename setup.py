"""Build script of the skewed_imu_fdi ament_python package (colcon uses this file)."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "skewed_imu_fdi"


def data_files_under(pattern: str) -> list[tuple[str, list[str]]]:
    """Files matching `pattern` to share/skewed_imu_fdi/, keeping their sub-folders."""
    by_dir: dict[str, list[str]] = {}
    for path in sorted(glob(pattern, recursive=True)):
        if os.path.isfile(path):
            by_dir.setdefault(os.path.dirname(path), []).append(path)
    return [(os.path.join("share", PACKAGE_NAME, d), files) for d, files in by_dir.items()]


setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        # config/**/*.yaml and *.json, and the real IMU recordings that scenario files refer to
        # (relative paths, ../../bags/real/...: the same from the repository and from share/)
        *data_files_under("config/**/*.yaml"),
        *data_files_under("config/**/*.json"),  # the Foxglove layout
        *data_files_under("bags/real/**/*"),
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
            "fdi_lifecycle_node = skewed_imu_fdi.nodes.fdi_node:lifecycle_main",
            "record = skewed_imu_fdi.nodes.record:main",
            "imu_array_adapter = skewed_imu_fdi.nodes.imu_array_adapter:main",
            "plot = skewed_imu_fdi.cli.plot:main",
            # the evaluation a user reruns (the developer harnesses, bench* and soak,
            # run as python -m skewed_imu_fdi.tools.NAME)
            "evaluate = skewed_imu_fdi.tools.evaluate:main",
            "campaign = skewed_imu_fdi.tools.campaign:main",
        ],
    },
)
