"""Shared test settings: headless matplotlib, a per-process ROS domain for ROS tests."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
