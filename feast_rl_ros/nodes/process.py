"""A node's process: its ``main()`` (:func:`run`) — our parameter-file check before rcl's, the
middleware's transports (:mod:`feast_rl_ros.nodes.transport`), SIGINT/SIGTERM, the spin loop
watched by the stall watch (:mod:`feast_rl_ros.nodes.stall`), the drain and save on the way
out, and a stuck shutdown that says where it is stuck."""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import itertools
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ..core.params import ParamError
from ..params_file import read_file
from ..params_file import ros_args as ros_args_of
from . import transport
from .stall import StallWatch

SHUTDOWN_LIMIT_S = 10.0
"""After SIGINT/SIGTERM a node that has not exited within this many seconds prints every
thread's stack (what it is stuck in) and exits with code 1, rather than hanging on."""


def make_executor(kind: str, context: Any = None) -> Any:
    """The executor of a node process (``single_threaded``: the settings refuse the others)."""
    return SingleThreadedExecutor(context=context)


def params_files(args: list[str]) -> list[str]:
    """The ``--params-file`` paths of a ROS command line (for error messages)."""
    return [b for a, b in itertools.pairwise(args) if a == "--params-file"]


def no_import_from_cwd() -> None:
    """``python -m`` puts the working directory first on ``sys.path``: a node never imports from
    there (a ``module:Env`` id, even an allowed one, comes from the installed packages)."""
    here = os.getcwd()
    sys.path[:] = [p for p in sys.path if p not in ("", ".", here)]


def _remove(path: str | None) -> None:
    if path is not None:
        with contextlib.suppress(OSError):
            os.unlink(path)


def _fatal(text: str) -> int:
    print(f"[FATAL] {text}", file=sys.stderr, flush=True)
    return 2


def run(factory: Callable[..., Any], args: list[str] | None = None) -> int:
    """A node's main (``factory``: a :class:`~feast_rl_ros.nodes.common.LearnerNode` class):
    init, spin with ``spin_once`` until SIGINT/SIGTERM or the node is finished, save on the way
    out.  Returns the exit code (2 for a settings or checkpoint error)."""
    args = sys.argv if args is None else args
    faulthandler.enable()  # a crash in a C extension prints every thread's Python stack first
    no_import_from_cwd()
    files = params_files(args)
    try:  # our reader first: rcl's errors for the same files are far less clear
        for f in files:
            read_file(f)
        ros_args_of(args)
    except ParamError as exc:
        return _fatal(str(exc))
    asked, profile = transport.prepare(os.environ)  # before the middleware starts
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        _remove(profile)
        return _fatal(f"ROS could not start with these arguments: {str(exc).splitlines()[0]}"
                      + (f" (parameter files: {', '.join(files)})" if files else ""))
    stop = threading.Event()

    def _stop(*_: Any) -> None:
        if not stop.is_set():  # a stuck shutdown says where it is stuck, and ends
            faulthandler.dump_traceback_later(SHUTDOWN_LIMIT_S, exit=True)
        stop.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _stop)
    node = None
    executor = None
    try:
        try:
            node = factory(ros_args=args)
        except (ParamError, ValueError) as exc:  # before any learning: name the files too
            text = str(exc)
            if files and not any(f in text for f in files):
                text += f" (parameter file{'s' if len(files) > 1 else ''}: {', '.join(files)})"
            return _fatal(text)
        node.transports = transport.in_use(asked, node.get_logger().info)
        _remove(profile)  # read when the node's participant was made
        profile = None
        executor = make_executor(node.settings.executor)
        executor.add_node(node)
        gc.collect()
        gc.freeze()  # the start-up objects: later collections need not walk them (latency)
        node.stall = StallWatch(on_hold=node.executor_held, on_end=node.executor_was_held,
                                starting=lambda: node.counters.steps < 2)
        node.stall.start()
        while not stop.is_set() and rclpy.ok() and not node.finished:
            executor.spin_once(timeout_sec=0.1)
            node.stall.beat()
        # the drain is not watched: it may wait (up to NEUTRAL_CONFIRM s) for the neutral
        # command's acknowledgement, and the robot is stopped first by it
        node.stall.stop()
        # before saving, handle what has arrived or is due (e.g. the TD error of the last step)
        node.begin_drain()
        deadline = time.monotonic() + 2.0
        for i in range(1000):
            if not rclpy.ok() or (not node.busy() and i > 20) or time.monotonic() > deadline:
                break
            executor.spin_once(timeout_sec=0.01 if node.busy() else 0.0)
        if rclpy.ok() and node.configured:  # the final counters (the timer's may be a period old)
            try:
                node._publish_diagnostics()
            except Exception as exc:  # a report must not stop the save below
                node.get_logger().error(f"final diagnostics not published: {exc}")
            for _ in range(2):  # a moment for them to go out
                executor.spin_once(timeout_sec=0.05)
        return node.exit_code or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except RCLError:
        if not rclpy.ok():
            return 0
        raise
    finally:
        _remove(profile)
        if node is not None and node.stall is not None:
            node.stall.stop()  # when the loop above did not get to it (idempotent)
        if node is not None:
            node.finish()
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
