"""Ctrl-C on `feast-rl pipeline`: the nodes stop cleanly, no process is left, the episodes so far
are written."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("rclpy")

from feast_rl_ros.pipeline import die_with_parent
from test.rosutil import ROOT, domain_id, domain_node_pids, ros_env

pytestmark = pytest.mark.ros


def _as_background_job() -> None:
    """Started as a non-interactive shell starts ``cmd &``: SIGINT ignored (Python then installs
    no KeyboardInterrupt handler of its own; the pipeline must still stop on SIGINT)."""
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_ctrl_c_stops_every_node(tmp_path):
    d = domain_id()
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "feast_rl_ros.cli", "pipeline", "--episodes", "100000",
                          "--out", str(out), "--domain-id", str(d)], env=ros_env(tmp_path, 0),
                         cwd=ROOT, stderr=subprocess.PIPE, text=True, preexec_fn=_as_background_job)
    assert p.stderr is not None
    lines: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [lines.put(x) for x in p.stderr], daemon=True)
    reader.start()  # the nodes' prefixed log lines come through the pipeline
    try:
        seen: list[str] = []
        deadline = time.monotonic() + 60

        def started() -> bool:  # every node up (in whatever order their lines come)
            text = "".join(seen)
            return "[env_bridge" in text and "[actor_critic] [INFO]" in text

        while not started():
            left = deadline - time.monotonic()
            assert left > 0, "".join(seen)
            with contextlib.suppress(queue.Empty):
                seen.append(lines.get(timeout=left))
        assert len(domain_node_pids(d)) == 3
        p.send_signal(signal.SIGINT)
        try:
            code = p.wait(timeout=60)
        finally:
            reader.join(timeout=10)
            rest = "".join(lines.get() for _ in range(lines.qsize()))
        assert code == 130, rest
    except subprocess.TimeoutExpired:
        raise AssertionError(f"no exit within 60 s of SIGINT:\n{''.join(seen)}{rest}") from None
    finally:
        if p.poll() is None:  # a failed check: no pipeline left running
            p.kill()
    assert "interrupted" in rest
    assert domain_node_pids(d) == []
    assert (out / "episodes.csv").read_text().startswith("seed,episode,length,return")
    assert os.path.isdir(out / "ros_log")
