"""Ctrl-C on `feast-rl pipeline`: the nodes stop cleanly, no process is left, the episodes so far
are written."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from test.rosutil import ROOT, domain_id, ros_env

pytestmark = pytest.mark.ros


def _node_pids(domain: int) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
            env = (d / "environ").read_bytes()
        except OSError:
            continue
        if b"feast_rl_ros.nodes." in cmd and f"ROS_DOMAIN_ID={domain}\0".encode() in env:
            pids.append(int(d.name))
    return pids


def test_ctrl_c_stops_every_node(tmp_path):
    d = domain_id()
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--episodes", "100000",
                          "--out", str(out), "--domain-id", str(d)], env=ros_env(tmp_path, 0),
                         cwd=ROOT, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    seen = []
    assert p.stderr is not None
    for line in p.stderr:  # the nodes' prefixed log lines come through the pipeline
        seen.append(line)
        if "[env_bridge" in "".join(seen) and "[actor_critic] [INFO]" in line:
            break
        assert time.monotonic() < deadline, "".join(seen)
    assert len(_node_pids(d)) == 3
    p.send_signal(signal.SIGINT)
    rest = p.stderr.read()
    assert p.wait(timeout=30) == 130, rest
    assert "interrupted" in rest
    assert _node_pids(d) == []
    assert (out / "episodes.csv").read_text().startswith("seed,episode,length,return")
    assert os.path.isdir(out / "ros_log")
