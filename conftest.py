"""Repository-root conftest: puts the source tree first on sys.path for the unit tests and
keeps DDS on loopback for everything pytest starts (test/conftest.py holds the fixtures)."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
