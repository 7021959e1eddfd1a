"""Shared test settings: headless matplotlib; for ROS tests, logs in a temporary directory,
localhost discovery, and the ``ros`` fixture (one rclpy context per test, see test/rosutil.py)."""

from __future__ import annotations

import os
import tempfile

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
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
