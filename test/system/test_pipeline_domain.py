"""`feast-rl pipeline` beside a running robot: with ``ROS_DOMAIN_ID`` set (and no
``--domain-id``) its nodes run on that domain, and it says so (it used to pick a domain of its
own, where the nodes never saw the robot)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")

from test.rosutil import ROOT, domain_id, domain_node_pids, ros_env

pytestmark = pytest.mark.ros


def test_the_pipeline_runs_on_ros_domain_id_and_says_so(tmp_path):
    d = domain_id()
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--episodes", "3",
                          "--out", str(out)], env=ros_env(tmp_path, d), cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        seen = 0
        while seen < 3 and p.poll() is None and time.monotonic() < deadline:
            seen = max(seen, len(domain_node_pids(d)))  # the three nodes, on domain d
            time.sleep(0.05)
        text, _ = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, text
    assert f"ROS domain {d} (from ROS_DOMAIN_ID)" in text, text
    assert seen == 3, f"{seen} node processes seen on domain {d}:\n{text}"
    assert len((out / "episodes.csv").read_text().splitlines()) == 4  # a header, 3 episodes
