"""``feast-rl pipeline``: the three ROS 2 nodes as separate processes, without ``ros2 launch``.

Starts ``env_bridge``, ``clustering`` and ``actor_critic`` (``python -m feast_rl_ros.nodes.<x>``)
with the preset as their ``--params-file`` on a ROS domain of their own, streams their logs with a
prefix per node, follows the ``episode`` topic for the progress bar, and writes
``OUT/episodes.csv`` (the format of ``feast-rl train``) and ``OUT/learning_curve.png``.  It stops
the nodes with SIGINT (they save their checkpoints) when the episodes are done, on Ctrl-C, or when
one of them exits, and kills what is left after a grace period: no process outlives it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .monitor import OwnNodes

NODES = ("env_bridge", "clustering", "actor_critic")


class PipelineError(RuntimeError):
    """A node failed or the pipeline made no progress."""


def die_with_parent() -> None:
    """``preexec_fn`` of a child process: SIGTERM when its parent dies (Linux PR_SET_PDEATHSIG)."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


def stop_processes(procs: dict[str, subprocess.Popen], grace: float = 15.0) -> dict[str, int]:
    """SIGINT (and SIGCONT) every process still running (a node saves and exits), wait up to ``grace`` s in
    all, then SIGKILL what is left (its process group: the children are session leaders);
    returns the exit codes."""
    for p in procs.values():
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(signal.SIGINT)
                p.send_signal(signal.SIGCONT)  # a paused node too: it saves and exits
    deadline = time.monotonic() + grace
    codes = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            codes[name] = p.wait()
    return codes


def node_env(domain_id: int, log_dir: Path | None = None, localhost: bool = False
             ) -> dict[str, str]:
    """The environment of a node process: its ROS domain, localhost discovery (always with
    ``localhost``, else unless the caller set a range; ``ROS_LOCALHOST_ONLY`` is deprecated and
    conflicts with it: removed), unbuffered and uncoloured output, headless matplotlib, and its
    ROS logs in ``log_dir``."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if localhost:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.update(PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0", MPLBACKEND="Agg")
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        env["ROS_LOG_DIR"] = str(log_dir)
    return env


def node_command(name: str, params_file: Path, params: dict[str, Any],
                 more_files: tuple[Path, ...] = ()) -> list[str]:
    """``python -m feast_rl_ros.nodes.<name>`` with ``params_file`` (then ``more_files``, each
    winning over the ones before) and ``params`` as ``-p`` (winning over every file)."""
    cmd = [sys.executable, "-m", f"feast_rl_ros.nodes.{name}", "--ros-args"]
    for f in (params_file, *more_files):
        cmd += ["--params-file", str(f)]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={_ros_value(v)}"]
    return cmd


def _ros_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_ros_value(x) for x in v) + "]"
    return str(v)


def choose_domain(given: int | None) -> tuple[int, str]:
    """The pipeline's ROS domain and why: ``--domain-id``, else ``ROS_DOMAIN_ID`` (beside a
    running robot the nodes must be on its domain), else a free one of its own."""
    if given is not None:
        return given, "--domain-id"
    env = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if env:
        if not env.isdigit() or not 0 <= int(env) <= 232:
            raise ValueError(f"ROS_DOMAIN_ID={env!r}: a domain is an integer in 0..232")
        return int(env), "from ROS_DOMAIN_ID"
    return free_domain_id(), "a free one: set ROS_DOMAIN_ID or --domain-id to join a robot's"


def free_domain_id() -> int:
    """A domain id in 1..232 (Fast DDS exits above 232), derived from the pid."""
    return 1 + (os.getpid() * 7 + int(time.time())) % 232


@dataclass
class PipelineRun:
    lengths: list[int] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    ends: list[str] = field(default_factory=list)  # per episode: terminated, truncated or none
    steps: int = 0
    seconds: float = 0.0
    exit_codes: dict[str, int | None] = field(default_factory=dict)


class Pipeline:
    """The three node processes and a small monitor node in this process."""

    def __init__(self, params_file: Path, episodes: int, seed: int, domain_id: int | None = None,
                 node_params: dict[str, dict[str, Any]] | None = None, log_dir: Path | None = None,
                 log: Callable[[str], None] | None = None, stall_timeout: float = 60.0,
                 namespace: str = "", run_id: int | None = None,
                 episode_timeout: float | None = None, composed: bool = False) -> None:
        self.params_file = Path(params_file)
        self.episodes = episodes
        self.seed = seed
        self.domain_id = free_domain_id() if domain_id is None else domain_id
        if not 0 <= self.domain_id <= 232:
            raise ValueError(f"domain id {self.domain_id}: Fast DDS needs 0..232")
        self.node_params = node_params or {}
        self.log_dir = log_dir
        self.log = log or (lambda line: print(line, file=sys.stderr, flush=True))
        self.stall_timeout = stall_timeout
        self.episode_timeout = episode_timeout  # also fail when no episode ends for this long
        self.procs: dict[str, subprocess.Popen] = {}
        self.result = PipelineRun()  # filled as episodes arrive, also when a run is interrupted
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
        import random

        from .nodes.protocol import RUN_ID_LIMIT

        self.run_id = run_id or random.SystemRandom().randrange(1, RUN_ID_LIMIT)
        """Every node of this run gets it: only this run's messages drive the run, and only its
        bridge's episode reports are counted."""
        self.foreign_episodes = 0
        self._threads: list[threading.Thread] = []
        self.own = OwnNodes(self.namespace)
        self.composed = composed
        """The three nodes in one process (:mod:`feast_rl_ros.nodes.composed`), not three."""
        self._node_file: Path | None = None

    def env(self) -> dict[str, str]:
        return node_env(self.domain_id, self.log_dir)

    def _params(self, name: str) -> dict[str, Any]:
        params = {"seed": self.seed, "run_id": self.run_id, **self.node_params.get(name, {})}
        if name == "env_bridge":
            params["max_episodes"] = self.episodes
        return params

    def start(self) -> None:
        env = self.env()
        if self.composed:
            self._start("composed", self._composed_command(), env, NODES)
            return
        for name in NODES:
            cmd = node_command(name, self.params_file, self._params(name))
            if self.namespace:
                cmd += ["-r", f"__ns:={self.namespace}"]
            self._start(name, cmd, env, (name,))

    def _composed_command(self) -> list[str]:
        """One process for the three nodes: what only one node has goes into a parameter file of
        this run under that node's name (a ``-p`` would reach all three)."""
        import yaml

        fd, path = tempfile.mkstemp(prefix="feast_rl_ros_params_", suffix=".yaml")
        shared = {"seed": self.seed, "run_id": self.run_id}
        own = {name: {k: v for k, v in self._params(name).items() if k not in shared}
               for name in NODES}
        doc = {f"/**/{name}": {"ros__parameters": v} for name, v in own.items() if v}
        with os.fdopen(fd, "w") as fh:
            yaml.safe_dump(doc, fh)
        self._node_file = Path(path)
        cmd = node_command("composed", self.params_file, shared, (self._node_file,))
        if self.namespace:
            cmd += ["-r", f"__ns:={self.namespace}"]
        return cmd

    def _start(self, name: str, cmd: list[str], env: dict[str, str], roles: tuple[str, ...]
               ) -> None:
        p = subprocess.Popen(cmd, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             bufsize=1, start_new_session=True, preexec_fn=die_with_parent)
        self.procs[name] = p
        for role in roles:
            self.own.pids[role] = p.pid
        t = threading.Thread(target=self._pump, args=(name, p), daemon=True)
        t.start()
        self._threads.append(t)

    def _pump(self, name: str, p: subprocess.Popen) -> None:
        assert p.stdout is not None
        width = max(map(len, (*NODES, *self.procs)))
        for line in p.stdout:
            self.log(f"[{name:<{width}}] {line.rstrip()}")

    def stop(self, grace: float = 15.0) -> dict[str, int | None]:
        """SIGINT every node (they save and exit), then SIGKILL what is left after ``grace`` s."""
        stop_processes(self.procs, grace)
        for t in self._threads:
            t.join(timeout=2.0)
        if self._node_file is not None:
            self._node_file.unlink(missing_ok=True)
        return {n: p.returncode for n, p in self.procs.items()}

    def run(self, on_episode: Callable[[int, int, float], None] | None = None) -> PipelineRun:
        """Start, follow the episodes until ``episodes`` are done (and their last step was learned),
        stop.  Raises :class:`PipelineError` if a node exits early or nothing happens for
        ``stall_timeout`` seconds; KeyboardInterrupt stops the nodes and propagates."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64MultiArray, String

        from .nodes import protocol as P
        from .nodes.common import EPISODE_QOS, INFO_SUB_QOS
        from .nodes.peers import INFO_TOPIC, instance_of

        # the monitor must discover the nodes the way they discover each other
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        from rclpy.signals import SignalHandlerOptions

        ctx = rclpy.Context()
        # Ctrl-C stays Python's (KeyboardInterrupt, stopping the nodes below): rclpy's handler
        # would also shut the monitor's context down under it
        rclpy.init(context=ctx, domain_id=self.domain_id, args=[],
                   signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node("pipeline_monitor", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        result = self.result
        seen: dict[int, tuple[int, float]] = {}
        progress = {"t": time.monotonic()}
        own = self.own

        def on_ep(msg: Any, info: Any) -> None:
            instance = instance_of(info)
            if own.is_bridge(instance):
                take(msg.data)
            elif not own.hold(instance, msg.data):
                self.foreign_episodes += 1  # another process on this domain: not our bridge

        def take(data: Any) -> None:
            try:
                e, n, ret, term, trunc = P.decode_episode(data, self.run_id)
            except P.ProtocolError:
                return
            if e in seen:
                return
            seen[e] = (n, ret, "terminated" if term else "truncated" if trunc else "none")
            progress["t"] = progress["episode_t"] = time.monotonic()
            if on_episode is not None:
                on_episode(len(seen) - 1, n, ret)

        def on_diag(msg: Any, info: Any) -> None:
            instance = instance_of(info)
            for st in msg.status:
                name = own.node_of(instance, st)
                if name is None:
                    continue
                if name == "env_bridge":
                    steps = next((kv.value for kv in st.values if kv.key == "steps"), None)
                    if steps != progress.get("steps"):
                        progress["t"], progress["steps"] = time.monotonic(), steps
                text = own.status(name, st.level, st.message)
                if text is not None:
                    self.log(text)

        def on_info(role: str) -> Callable[[Any, Any], None]:
            def cb(msg: Any, info: Any) -> None:
                instance = instance_of(info)
                text = own.offer(role, msg.data, instance, self.run_id)
                if text is not None:
                    self.log(text)
                if own.is_bridge(instance):
                    for data in own.release(instance):  # its reports that came first
                        take(data)
            return cb

        node.create_subscription(Float64MultiArray, f"{self.namespace}/episode", on_ep, EPISODE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        for role, topic in INFO_TOPIC.items():
            node.create_subscription(String, f"{self.namespace}/{topic}", on_info(role),
                                     INFO_SUB_QOS)
        t0 = time.monotonic()
        try:
            self.start()
            while True:
                ex.spin_once(timeout_sec=0.1)
                dead = {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}
                if dead:
                    raise PipelineError(f"node(s) exited early: {dead} (see their log lines above)")
                if len(seen) >= self.episodes:
                    break  # in lock-step an episode is announced once its last step was learned
                if time.monotonic() - progress["t"] > self.stall_timeout:
                    raise PipelineError(f"no progress for {self.stall_timeout:.0f} s"
                                        + own.errors_text())
                if self.episode_timeout is not None and \
                        time.monotonic() - progress.get("episode_t", t0) > self.episode_timeout:
                    raise PipelineError(f"no episode ended for {self.episode_timeout:.0f} s")
        finally:
            result.seconds = time.monotonic() - t0
            self.foreign_episodes += own.unclaimed()
            result.exit_codes = self.stop()
            ex.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
            for e in sorted(seen):
                result.lengths.append(seen[e][0])
                result.returns.append(seen[e][1])
                result.ends.append(seen[e][2])
            result.steps = sum(result.lengths)
        return result


def describe_source(preset: Any) -> str:
    """What the environment is: a gymnasium id, or a robot's topics."""
    bridge = preset.extra["env_bridge"][0]
    if bridge.source != "topics":
        return preset.env.env_id
    topics = [s["topic"] for s in bridge.observation_specs()]
    ends = [e for e in (bridge.terminal_topic and f"Bool {bridge.terminal_topic}",
                        bridge.end_topic and f"any message on {bridge.end_topic}",
                        bridge.end_reward and f"reward {bridge.end_reward}",
                        bridge.end_observation and "observation bounds",
                        preset.env.max_episode_steps and f"{preset.env.max_episode_steps} steps")
            if e]
    return (f"robot topics: observations {', '.join(topics)}, reward {bridge.reward_topic},"
            f" commands {bridge.action_topic}, episode ends: {'; '.join(ends) or 'none'}"
            f" (final state {bridge.final_state.replace('_', ' ')})")


LEARNERS = ("clustering", "actor_critic")


def learner_checkpoints(out: Path, node_params: dict[str, dict[str, Any]], replace: bool
                        ) -> dict[str, Path]:
    """Where the learners save what they learned: ``OUT/checkpoints/<node>.npz`` (written as they
    exit), unless ``--set`` gave a ``checkpoint_path``; with ``--force`` an earlier run's files
    go first (a node restores a file it finds: the new run would continue the old one).
    Returns the paths set here."""
    saved: dict[str, Path] = {}
    folder = out / "checkpoints"
    for node in LEARNERS:
        params = node_params.setdefault(node, {})
        if params.get("checkpoint_path"):
            continue
        path = (folder / f"{node}.npz").resolve()
        stale = [path, path.with_name(f"{node}.prev.npz")]
        if any(p.exists() for p in stale):
            if not replace:
                from .config import PresetError

                raise PresetError(f"--out {out}: {path.name} of an earlier run is there; --force"
                                  " replaces it")
            for p in stale:
                p.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        params["checkpoint_path"] = str(path)
        saved[node] = path
    return saved


def run_pipeline_cli(args: Any) -> int:
    """The ``feast-rl pipeline`` command (arguments from :mod:`feast_rl_ros.cli`)."""
    import json

    from tqdm import tqdm

    from .clitools import merge, prepare_out, seed_overrides
    from .config import load_preset, set_overrides
    from .experiments.plots import learning_curves
    from .experiments.store import RunResult, write_csv

    sets = set_overrides(args.set)
    preset = load_preset(args.preset, merge(seed_overrides(args.seed), sets),
                         namespace=args.namespace)  # a bad preset fails here, before any node
    node_params: dict[str, dict[str, Any]] = {sec: {k: v.value for k, v in vals.items()}
                                              for sec, vals in sets.items()}
    domain, where = choose_domain(args.domain_id)  # before anything is written
    out = Path(args.out)
    prepare_out(out, force=args.force)
    saved = learner_checkpoints(out, node_params, replace=args.force)
    bar = tqdm(total=args.episodes, desc="episodes", unit="ep", dynamic_ncols=True, file=sys.stderr,
               mininterval=0.5, disable=args.quiet)
    recent: list[int] = []

    def on_episode(i: int, length: int, ret: float) -> None:
        recent.append(length)
        del recent[:-100]
        bar.update(1)
        bar.set_postfix_str(f"mean length (last 100) {sum(recent) / len(recent):.1f}", refresh=False)

    def log(line: str) -> None:
        if not args.quiet or "[ERROR]" in line or "[FATAL]" in line or "[WARN" in line:
            bar.write(line, file=sys.stderr)

    pipe = Pipeline(preset.path, args.episodes, args.seed, domain, node_params,
                    log_dir=out / "ros_log", log=log, namespace=args.namespace,
                    composed=args.composed)
    source = describe_source(preset)
    ns = f", namespace {pipe.namespace}" if pipe.namespace else ""
    print(f"feast-rl pipeline: {source}; preset {preset.path}, seed {args.seed}, run {pipe.run_id},"
          f" ROS domain {pipe.domain_id} ({where}){ns}; nodes: {', '.join(NODES)}"
          + (" in one process" if args.composed else ""), file=sys.stderr)
    code = 0
    terminated: list[int] = []

    def on_sigterm(signum: int, frame: Any) -> None:  # SIGTERM stops the run as Ctrl-C does
        terminated.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    # Ctrl-C as a KeyboardInterrupt even when this process was started with SIGINT ignored (as a
    # non-interactive shell starts a background job), where Python installs no handler of its own
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        run = pipe.run(on_episode)
    except KeyboardInterrupt:
        print("feast-rl pipeline: " + ("terminated" if terminated else "interrupted") +
              "; the nodes were stopped", file=sys.stderr)
        code, run = 128 + (signal.SIGTERM if terminated else signal.SIGINT), pipe.result
    except PipelineError as exc:
        print(f"feast-rl pipeline: error: {exc}", file=sys.stderr)
        code, run = 1, pipe.result
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
    bar.close()
    result = RunResult(seeds=[args.seed], lengths=[run.lengths], returns=[run.returns],
                       steps=run.steps, seconds=run.seconds)
    write_csv(out / "episodes.csv", result)
    label = preset.env.env_id if preset.extra["env_bridge"][0].source != "topics" else "robot"
    if run.lengths:
        higher = sum(run.returns) > 0
        learning_curves({"proposed (3 ROS nodes)": result.matrix()}, out / "learning_curve.png",
                        f"{label}, preset {Path(str(preset.path)).stem}, ROS pipeline",
                        higher_is_better=higher)
    bad = {n: c for n, c in run.exit_codes.items() if c not in (0, None)}
    if bad:
        print(f"feast-rl pipeline: node exit codes {bad}", file=sys.stderr)
        code = code or 1
    if pipe.foreign_episodes:
        print(f"feast-rl pipeline: ignored {pipe.foreign_episodes} episode report(s) of another run"
              " on this domain (another env_bridge?)", file=sys.stderr)
    summary = {"source": source, "preset": str(preset.path), "seed": args.seed, "run_id": pipe.run_id,
               "domain_id": pipe.domain_id, "namespace": pipe.namespace or "/",
               "composed": bool(args.composed),
               "episodes": len(run.lengths), "steps": run.steps, "seconds": round(run.seconds, 3),
               "exit_code": code, "foreign_episode_reports": pipe.foreign_episodes,
               "mean_length_last_100": (sum(run.lengths[-100:]) / len(run.lengths[-100:]))
               if run.lengths else None, "node_params": node_params,
               "checkpoints": {n: str(p) for n, p in saved.items()}}
    (out / "run.json").write_text(json.dumps(summary, indent=2) + "\n")
    n = len(run.lengths)
    last = run.lengths[-100:]
    print(f"{label}: {n} episodes through 3 ROS nodes{' in one process' if args.composed else ''}"
          f" in {run.seconds:.1f} s"
          f" ({run.steps / max(run.seconds, 1e-9):,.0f} steps/s incl. start-up); mean length last"
          f" 100: {sum(last) / max(len(last), 1):.1f}; wrote {out}/episodes.csv, run.json,"
          " learning_curve.png" + (", checkpoints/ (feast-rl evaluate takes them)" if saved else ""))
    return code
