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
from collections.abc import Callable, Sequence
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
    return run_nodes((factory,), args)


def run_nodes(factories: Sequence[Callable[..., Any]], args: list[str] | None = None) -> int:
    """:func:`run` for one or more nodes in this process, on one executor (a composition, as a
    ROS component container holds several nodes): the same nodes, each made as its own process
    would make it; one stall watch for the executor they share; the first to finish (a fatal
    error) ends them all.  Returns the largest exit code."""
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
    nodes: list[Any] = []
    executor = None
    watch = None
    try:
        for factory in factories:
            try:
                nodes.append(factory(ros_args=args))
            except (ParamError, ValueError) as exc:  # before any learning: name the files too
                text = str(exc)
                if files and not any(f in text for f in files):
                    text += f" (parameter file{'s' if len(files) > 1 else ''}: {', '.join(files)})"
                return _fatal(text)
        transports = transport.in_use(asked, nodes[0].get_logger().info)
        _remove(profile)  # read when the first node's participant was made
        profile = None
        executor = make_executor(nodes[0].settings.executor)
        for node in nodes:
            node.transports = transports
            executor.add_node(node)
        gc.collect()
        gc.freeze()  # the start-up objects: later collections need not walk them (latency)
        watch = StallWatch(on_hold=lambda held: [n.executor_held(held) for n in nodes],
                           on_end=lambda hold: [n.executor_was_held(hold) for n in nodes],
                           starting=lambda: any(n.counters.steps < 2 for n in nodes))
        for node in nodes:
            node.stall = watch
        watch.start()
        while not stop.is_set() and rclpy.ok() and not any(n.finished for n in nodes):
            executor.spin_once(timeout_sec=0.1)
            watch.beat()
        # the drain is not watched: it may wait (up to NEUTRAL_CONFIRM s) for the neutral
        # command's acknowledgement, and the robot is stopped first by it
        watch.stop()
        # before saving, handle what has arrived or is due (e.g. the TD error of the last step)
        for node in nodes:
            node.begin_drain()
        deadline = time.monotonic() + 2.0
        for i in range(1000):
            busy = any(n.busy() for n in nodes)
            if not rclpy.ok() or (not busy and i > 20) or time.monotonic() > deadline:
                break
            executor.spin_once(timeout_sec=0.01 if busy else 0.0)
        if rclpy.ok():  # the final counters (the timer's may be a period old)
            for node in nodes:
                if not node.configured:
                    continue
                try:
                    node._publish_diagnostics()
                except Exception as exc:  # a report must not stop the save below
                    node.get_logger().error(f"final diagnostics not published: {exc}")
            for _ in range(2):  # a moment for them to go out
                executor.spin_once(timeout_sec=0.05)
        return max(n.exit_code or 0 for n in nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except RCLError:
        if not rclpy.ok():
            return 0
        raise
    finally:
        _remove(profile)
        if watch is not None:
            watch.stop()  # when the loop above did not get to it (idempotent)
        for node in nodes:
            node.finish()
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
