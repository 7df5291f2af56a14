"""The test session keeps DDS on loopback and hands out private ROS domains."""

from __future__ import annotations

import os


def test_discovery_is_localhost() -> None:
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_ros_domain_id_fixture(ros_domain_id: int) -> None:
    assert 1 <= ros_domain_id <= 100
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain_id)
