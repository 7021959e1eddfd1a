"""ROS tests: logs in a temporary directory, localhost discovery, one context per test."""

from __future__ import annotations

import os
import tempfile

import pytest

os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="feast_ros_log_"))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)


@pytest.fixture
def ros():
    pytest.importorskip("rclpy")
    from test.rosutil import Ros

    r = Ros()
    try:
        yield r
    finally:
        r.close()
