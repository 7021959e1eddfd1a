"""Helpers of the ROS tests: an isolated ROS environment per test, waits with deadlines."""

from __future__ import annotations

import dataclasses
import gc
import itertools
import os
import random
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_rng = random.Random(os.getpid() ^ time.time_ns())
_used: set[int] = set()
_counter = itertools.count()


def _senders_named() -> bool:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return int(version("rclpy").split(".")[0]) >= 9
    except (PackageNotFoundError, ValueError):
        return True


SENDERS_NAMED = _senders_named()
"""Whether rclpy names the sender of each message (``publisher_gid`` in MessageInfo: rclpy 9,
Kilted; rclpy 7.1, Jazzy, does not, so there a stranger that copies the run id is not told
apart from a peer: docs/ros.md, "Jazzy and Kilted")."""


def needs_named_senders(test):
    """Skip ``test`` where rclpy names no sender (Jazzy): what it checks cannot hold there."""
    import pytest

    return pytest.mark.skipif(not SENDERS_NAMED, reason="this rclpy names no sender of a message"
                              " (Jazzy): a stranger is not told from a peer")(test)


def domain_id() -> int:
    """A ROS domain id in 1..232 not used before by this test process (Fast DDS exits above 232)
    and never by another worker of the same run (pytest-xdist's ``-n``: worker k of n takes the
    ids d with d % n == k)."""
    n = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    k = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    mine = [d for d in range(1, 233) if d % n == k % n and d not in _used]
    if not mine:
        raise RuntimeError("every ROS domain id of this test worker is used")
    d = _rng.choice(mine)
    _used.add(d)
    return d


def ros_env(tmp: Path, domain: int) -> dict[str, str]:
    """Environment for a child ROS process: its own domain, localhost discovery, logs in ``tmp``."""
    from feast_rl_ros.pipeline import node_env

    return node_env(domain, tmp / "ros_log", localhost=True)


def run_proc(cmd: list[str], timeout: float, env: dict[str, str] | None = None,
             **kw: object) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, capture_output=True, text=True)``, except that a child still running
    after ``timeout`` s gets SIGABRT first: Python's faulthandler (PYTHONFAULTHANDLER) prints
    every thread's stack, and the test fails with where the child was stuck."""
    import signal

    from feast_rl_ros.pipeline import die_with_parent

    env = {**(os.environ if env is None else env), "PYTHONFAULTHANDLER": "1"}
    p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=die_with_parent, **kw)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.send_signal(signal.SIGABRT)
        try:
            out, err = p.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
        raise AssertionError(f"{' '.join(map(str, cmd))}: still running after {timeout:g} s;"
                             f" its stacks:\n{err[-8000:]}") from None
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


_DRIVER = """\
import importlib, os, sys, time
module = importlib.import_module(sys.argv[1])
with open(os.environ["FEAST_T0"], "w") as fh:
    fh.write(repr(time.monotonic()))
sys.argv = [sys.argv[1], *sys.argv[2:]]
sys.exit(module.main())
"""


@dataclasses.dataclass
class Measured:
    """A child process run to its end: exit code, output, the whole run's and the command's own
    seconds (after the imports every command pays), and its peak memory (MB)."""

    returncode: int
    stdout: str
    stderr: str
    seconds: float
    own_seconds: float
    peak_mb: float

    def one_line_refusal(self, fragment: str) -> None:
        """Assert a refusal: exit 2, one line on stderr holding ``fragment``, no traceback."""
        lines = [x for x in self.stderr.splitlines() if x.strip()]
        assert self.returncode == 2, self
        assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in self.stderr, self


def measure(module: str, args: list[str], timeout: float = 60.0,
            env: dict[str, str] | None = None, cwd: Path | None = None) -> Measured:
    """``module.main()`` with ``args`` as its command line (what ``python -m module args``
    runs) in a child of its own: its peak memory from the kernel (``wait4``'s rusage of that
    child alone), its time from its start and from the moment ``module`` was imported (the
    start-up every command pays, not the command's work)."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="measure_") as tmp:
        t0_file, out, err = Path(tmp) / "t0", Path(tmp) / "out", Path(tmp) / "err"
        full_env = {**(os.environ if env is None else env), "FEAST_T0": str(t0_file),
                    "PYTHONFAULTHANDLER": "1"}
        start = time.monotonic()
        with open(out, "w") as fo, open(err, "w") as fe:
            p = subprocess.Popen([sys.executable, "-c", _DRIVER, module, *args],
                                 stdout=fo, stderr=fe, env=full_env, cwd=cwd)
        deadline = start + timeout
        while True:  # the child's own rusage: reaped here with wait4, not by Popen
            pid, status, usage = os.wait4(p.pid, os.WNOHANG)
            if pid:
                end = time.monotonic()
                break
            if time.monotonic() > deadline:
                p.kill()
                os.wait4(p.pid, 0)
                raise AssertionError(f"{module} {args}: still running after {timeout:g} s;"
                                     f" {err.read_text()[-2000:]}")
            time.sleep(0.01)
        p.returncode = os.waitstatus_to_exitcode(status)
        t0 = float(t0_file.read_text()) if t0_file.exists() and t0_file.read_text() else start
        return Measured(p.returncode, out.read_text(), err.read_text(), end - start, end - t0,
                        usage.ru_maxrss / 1024)


def wait_for(cond: Callable[[], bool], timeout: float, spin: Callable[[], None] | None = None,
             what: str = "condition") -> None:
    """Spin (or poll) until ``cond()`` holds; AssertionError after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        if spin is not None:
            spin()
        else:
            time.sleep(0.01)


def node_proc(name: str, env: dict[str, str], params_file: Path, params: dict[str, object],
              log: Path) -> subprocess.Popen:
    from feast_rl_ros.pipeline import die_with_parent, node_command

    fh = open(log, "w")  # noqa: SIM115 - closed by the process owner via stop()
    return subprocess.Popen(node_command(name, params_file, params), env=env, stdout=fh,
                            stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True,
                            preexec_fn=die_with_parent)


def stop(procs: list[subprocess.Popen], timeout: float = 15.0) -> list[int]:
    """SIGINT every process, wait, SIGKILL stragglers; returns the exit codes."""
    from feast_rl_ros.pipeline import stop_processes

    return list(stop_processes(dict(enumerate(procs)), timeout).values())


def python() -> str:
    return sys.executable


class Ros:
    """An rclpy context on a domain of its own, an executor, and the nodes to clean up."""

    def __init__(self, domain: int | None = None) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from test.rosutil import domain_id

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id() if domain is None else domain, args=[])
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.nodes: list = []
        self.others: list[Ros] = []

    def other(self) -> Ros:
        """Another process as the nodes see it: a context (a DDS participant) of its own on this
        domain, spun with this one; its nodes are not the peers of this context's nodes."""
        o = Ros(self.ctx.get_domain_id())
        self.others.append(o)
        return o

    def add(self, node):
        self.nodes.append(node)
        self.ex.add_node(node)
        return node

    def remove(self, node) -> None:
        """Stop and destroy ``node`` (a node "process" that ends within the test)."""
        self.ex.remove_node(node)
        self.nodes.remove(node)
        node.destroy_node()
        gc.collect()  # rclpy's LifecycleNode is a reference cycle: its rcl node (and /rosout
        # publisher, which a later node of the same name would share) goes only when collected

    def node(self, name: str):
        return self.add(self.rclpy.create_node(name, context=self.ctx))

    def spin(self) -> None:
        self.ex.spin_once(timeout_sec=0.01 if not self.others else 0.002)
        for o in self.others:
            o.ex.spin_once(timeout_sec=0.002)

    def wait(self, cond, timeout: float = 10.0, what: str = "condition") -> None:
        from test.rosutil import wait_for

        wait_for(cond, timeout, self.spin, what)

    def call(self, client, request, timeout: float = 10.0, attempt: float = 3.0):
        """The service's answer; the request is sent again every ``attempt`` s until ``timeout``
        (a client new to the graph may be seen by the server only after its first request
        was dropped; the calls made here are safe to repeat)."""
        import time

        deadline = time.monotonic() + timeout
        assert client.wait_for_service(timeout_sec=timeout), "service not available"
        while True:
            fut = client.call_async(request)
            left = deadline - time.monotonic()
            self.ex.spin_until_future_complete(fut, timeout_sec=max(0.1, min(attempt, left)))
            if fut.done():
                return fut.result()
            client.remove_pending_request(fut)
            assert time.monotonic() < deadline, "service call timed out"

    def close(self) -> None:
        for o in self.others:
            o.close()
        self.ex.shutdown()
        for n in self.nodes:
            n.destroy_node()
        self.nodes.clear()
        gc.collect()  # see remove()
        self.rclpy.try_shutdown(context=self.ctx)


class Diag:
    """Every node's /diagnostics values as a test's ``ros`` context sees them: the first and the
    last report of each (by hardware id) and how many came."""

    def __init__(self, ros) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.last: dict[str, dict[str, str]] = {}
        self.first: dict[str, dict[str, str]] = {}
        self.count: dict[str, int] = {}
        ros.node("diag_watch").create_subscription(DiagnosticArray, "/diagnostics", self._on, 50)

    def _on(self, msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            self.first.setdefault(st.hardware_id, values)
            self.last[st.hardware_id] = values
            self.count[st.hardware_id] = self.count.get(st.hardware_id, 0) + 1

    def get(self, node: str, key: str) -> float:
        """The newest value, -1 before any report of ``node`` has it."""
        return float(self.last.get(node, {}).get(key, -1))


def _procs():
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            yield d


def domain_node_pids(domain: int) -> list[int]:
    """Pids of the node processes (``python -m feast_rl_ros.nodes.*``) on ROS domain ``domain``."""
    pids = []
    for d in _procs():
        try:
            cmd = (d / "cmdline").read_bytes()
            env = (d / "environ").read_bytes()
        except OSError:
            continue
        if b"feast_rl_ros.nodes." in cmd and f"ROS_DOMAIN_ID={domain}\0".encode() in env:
            pids.append(int(d.name))
    return pids


def session_pids(sid: int) -> list[int]:
    """Live (non-zombie) processes of session ``sid`` (a node is its own session leader)."""
    out = []
    for d in _procs():
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
        if fields[0] != "Z" and int(fields[3]) == sid:
            out.append(int(d.name))
    return out


def alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"
