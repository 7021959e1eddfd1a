"""Ctrl-C on `feast-rl pipeline`: the nodes stop cleanly, no process is left, the episodes so far
are written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

pytest.importorskip("rclpy")

from feast_rl_ros.pipeline import die_with_parent
from test.rosutil import ROOT, domain_id, domain_node_pids, ros_env

pytestmark = pytest.mark.ros


def test_ctrl_c_stops_every_node(tmp_path):
    d = domain_id()
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--episodes", "100000",
                          "--out", str(out), "--domain-id", str(d)], env=ros_env(tmp_path, 0),
                         cwd=ROOT, stderr=subprocess.PIPE, text=True, preexec_fn=die_with_parent)
    deadline = time.monotonic() + 60
    seen = []
    assert p.stderr is not None
    for line in p.stderr:  # the nodes' prefixed log lines come through the pipeline
        seen.append(line)
        if "[env_bridge" in "".join(seen) and "[actor_critic] [INFO]" in line:
            break
        assert time.monotonic() < deadline, "".join(seen)
    assert len(domain_node_pids(d)) == 3
    p.send_signal(signal.SIGINT)
    rest = p.stderr.read()
    assert p.wait(timeout=30) == 130, rest
    assert "interrupted" in rest
    assert domain_node_pids(d) == []
    assert (out / "episodes.csv").read_text().startswith("seed,episode,length,return")
    assert os.path.isdir(out / "ros_log")
