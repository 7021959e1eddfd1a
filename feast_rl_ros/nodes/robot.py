"""``env_bridge`` with ``source: topics``: a robot's own topics as the environment.

Wired by parameters alone (see ``docs/robots.md``):

* **observations**: ``observation_topics``, each topic through a :mod:`msg_adapters` observation
  adapter, concatenated in order; every dimension has a name (``pole_hinge.velocity``), listed
  at start and in ``env_info``;
* **reward**: ``reward_topic`` through ``reward_adapter`` (by default the adapter of the type the
  topic has on the ROS graph; options ``scale``, ``offset``, ``nonfinite``);
* **episode ends**, any combination, each terminated or truncated: a Bool ``terminal_topic``;
  any message on ``end_topic`` (of whatever type the graph says); a reward condition
  ``end_reward`` (``== 0``); an observation dimension leaving ``end_observation`` bounds; the
  step limit ``max_episode_steps`` (truncated).  ``final_state`` says which kind of robot it is:
  one that publishes the state its episode ends in (the end belongs to that state), or one that
  signals the end and then publishes its next start state (the end closes the episode at once,
  the next state opens the next one).  After an end: a neutral command, then a reset
  (:mod:`feast_rl_ros.nodes.robot_reset`); the next episode starts at the first fresh
  observation after it;
* **commands**: ``action_topic`` through ``action_adapter`` (its actions checked against
  ``n_actions``); ``neutral_action`` is sent on shutdown (and confirmed delivered), when the last
  command is older than ``action_timeout`` (a watchdog), and at each episode end;
* **types and QoS from the graph** (:mod:`feast_rl_ros.nodes.robot_graph`);
* **timing**: a step every 1 / ``rate_hz`` on the node's clock (``use_sim_time`` follows
  ``/clock``), or with ``rate_hz: 0`` one per message of the first observation topic.  The
  latency from the sensor message a step used to the command it produced, and the share of
  commands later than one control period, are on ``/diagnostics``.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np

from ..settings.nodes import BridgeSettings, yaml_value
from . import protocol as P
from .common import LOOP_QOS
from .robot_graph import SENSOR_DEPTH, SIGNAL_DEPTH, Wiring
from .robot_idle import IdleWatch
from .robot_reset import Resets
from .robot_safety import RobotSafety
from .robot_signals import RobotSignals

LATENCY_WINDOW = 5000
PIPELINE_TOPICS = ("observation", "reward", "episode", "env_info", "action", "spikes", "td_error",
                   "first_layer_spikes", "clustering_info", "actor_critic_info", "clustering_state",
                   "markers")
"""The three nodes' own topics (relative: in the nodes' namespace)."""


class RobotSource(RobotSafety, RobotSignals):
    """The robot side of ``env_bridge``: observations, reward, ends, resets and commands."""

    @property
    def s(self) -> BridgeSettings:
        """The bridge's settings now: an accepted ``ros2 param set`` (``action_timeout``,
        ``max_episodes``) replaces ``node.settings``, and applies from the next check on."""
        return self.node.settings

    def __init__(self, node: Any, s: BridgeSettings) -> None:
        import msg_adapters as ma
        from msg_adapters.ends import ObservationLimits, RewardCondition, StepInbox

        self.node = node
        node.counters.declare("no_fresh", "neutral", "lost_signals", "reset_retries", "reset_wait",
                              "ends_merged")
        self._check_names()
        self.adapters: dict[str, Any] = {}
        self.order: list[str] = []
        for spec in s.observation_specs():
            opts = {k: v for k, v in spec.items() if k not in ("topic", "adapter")}
            try:
                self.adapters[spec["topic"]] = ma.build_observation_adapter(spec["adapter"], **opts)
            except (KeyError, ValueError) as exc:
                raise ValueError(f"observation_topics, topic {spec['topic']!r}: {exc}") from None
            self.order.append(spec["topic"])
        self.assembler = ma.ObservationAssembler(self.adapters)
        if self.assembler.size is None:
            raise ValueError("observation_topics: every adapter needs a fixed size (e.g. joint_state"
                             " with joints, float64_multi_array with expected_length)")
        self.obs_dim = int(self.assembler.size)
        self.names = self.assembler.names
        self.bounds = None
        self.action_adapter, self.neutral_msg = build_actions(s)
        self.n_actions = [int(n) for n in self.action_adapter.n_actions]
        self._commands: dict[tuple[int, ...], Any] = {}
        self.reward_options = {k: v for k, v in s.reward_spec().items() if k != "adapter"}
        self.reward_adapter: Any = None
        if s.reward_spec().get("adapter"):
            self.reward_adapter = self._build_reward(s.reward_spec()["adapter"])
        self.end_reward = RewardCondition.parse(s.end_reward) if s.end_reward else None
        self.end_obs = ObservationLimits(yaml_value(s.end_observation, "end_observation"), self.names,
                                         self.obs_dim) if s.end_observation else None
        self.closes_itself = s.final_state == "not_published"
        self.inbox = StepInbox()       # rewards and ends, each to the step it was sent with
        self.fresh = False
        self.last_x: np.ndarray | None = None  # the state of the step last sent
        self.closing: float | None = None  # not_published: when an end signal came (monotonic)
        self.last_obs_time = 0.0
        self.last_command = (self._now(), True)  # (when, neutral): the robot starts stopped
        self.unanswered_since: float | None = None  # a step went out and no action came since
        self.watchdog_fired = False
        self.watchdog_late_s = 0.0  # the most the neutral went out after action_timeout
        self.executor_gap_s = 0.0   # the longest wait between two watchdog runs (a busy node)
        self._watchdog_ran = time.monotonic()
        self.obs_stamp_ns = 0          # source time of the newest sensor message
        self.obs_sent_here: int | None = None  # the same on this machine's clock (Resets.heard)
        self.step_stamps: dict[P.Key, tuple[int, int]] = {}  # step -> (sensor ns, tick ns)
        self.latency_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)    # sensor -> command
        self.latency_in_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)  # sensor -> this node
        self.latency_loop_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)  # learners' round trip
        self.late_flags: deque[bool] = deque(maxlen=LATENCY_WINDOW)  # command after its period
        self.period = 1.0 / s.rate_hz if s.rate_hz > 0 else 0.0  # else: the sensor's, measured
        self._intervals: deque[float] = deque(maxlen=200)
        self._last_first = 0.0
        self._n_intervals = 0
        self.graph = Wiring(node, s.topic_timeout)
        # (topic, publisher) -> (sequence number, source ns) of its last message
        self._seq: dict[tuple[str, bytes], tuple[int, int]] = {}
        self._sent_gaps: deque[int] = deque(maxlen=33)  # ns between consecutive states (sent)
        self._lost_states = 0  # states of the first observation topic lost since the last end
        self.signal_subs: list[Any] = []  # reward, terminal and end: drained before each step
        self.obs_subscribed = False
        self.idle = IdleWatch()  # no step for long: said (after too_long_s())
        self.cmd_pub = node.create_publisher(self.action_adapter.msg_type(), s.action_topic, LOOP_QOS)
        self.resets = Resets(node, s, self.graph, self._now)
        # the graph: every 0.5 s until every configured topic is resolved, then every 10 s (a
        # graph query costs the executor milliseconds: at 200 Hz it would show in the latency)
        self._graph_timer = node.create_timer(0.5, self._check_graph, clock=node.steady)
        self._graph_slow = False
        self._watchdog_timer = node.create_timer(self._watchdog_period(), self._watchdog)
        if s.rate_hz > 0:
            node.create_timer(1.0 / s.rate_hz, self._step)
        if self.neutral_msg is None:
            node.get_logger().info("no neutral command for this action adapter: set neutral_action"
                                   " to stop the robot on shutdown, stalls and episode ends")
        self._check_graph()

    def _check_names(self) -> None:
        """A robot topic must not be one of the pipeline's own (a driver's ``reward`` is not
        the loop's ``reward``): the agent then runs in a namespace of its own."""
        s, n = self.s, self.node
        own = {n.resolve_topic_name(t): t for t in PIPELINE_TOPICS}
        wired = [t["topic"] for t in s.observation_specs()] + [
            t for t in (s.reward_topic, s.terminal_topic, s.end_topic, s.action_topic,
                        s.reset_topic) if t]
        for t in wired:
            full = n.resolve_topic_name(t)
            if full in own:
                raise ValueError(f"robot topic '{t}' is {full}, the pipeline's own '{own[full]}'"
                                 " topic: run the three nodes in a namespace of their own (feast-rl"
                                 " pipeline --namespace agent, ros2 launch ... namespace:=agent,"
                                 " ros2 run ... -r __ns:=/agent) and give the robot's topics as"
                                 f" absolute names ('/{t.lstrip('/')}')")

    def topics(self) -> dict[str, Any]:
        """The wiring, for ``env_info`` and a run's header."""
        s = self.s
        return {k: v for k, v in {
            "observations": self.order, "reward": s.reward_topic, "terminal": s.terminal_topic,
            "end_topic": s.end_topic, "end_reward": s.end_reward,
            "end_observation": str(self.end_obs) if self.end_obs else "",
            "final_state": s.final_state,
            "max_episode_steps": self.node.env_cfg.max_episode_steps, "action": s.action_topic,
            "reset_topic": s.reset_topic, "reset_service": s.reset_service}.items() if v}

    # -- the ROS graph: types and QoS of the configured topics -----------------------------------
    def _build_reward(self, name: str) -> Any:
        import msg_adapters as ma

        try:
            return ma.build_reward_adapter(name, **self.reward_options)
        except (KeyError, ValueError) as exc:
            raise ValueError(f"reward_adapter: {exc}") from None

    def _check_graph(self) -> None:
        """Subscribe each configured topic once its publisher is on the graph (type and QoS from
        it; the signals before the observations, so that the executor, which serves ready
        subscriptions in creation order, takes a reward or end that arrives with an observation
        first), and report what is missing or wrong."""
        import msg_adapters as ma
        from msg_adapters import import_message

        s, g = self.s, self.graph
        want = self.reward_adapter.type_name if self.reward_adapter is not None else None
        actual = g.check(s.reward_topic, want, "reward topic")
        if actual is not None and s.reward_topic not in g.subscribed:
            if self.reward_adapter is None:
                try:
                    self.reward_adapter = ma.build_reward_adapter(actual, **self.reward_options)
                except (KeyError, ValueError) as exc:
                    g.report(f"reward topic {s.reward_topic}", f"reward topic '{s.reward_topic}'"
                             f" is {actual}: no reward adapter reads it ({exc})", stops=True)
            if self.reward_adapter is not None:
                self.signal_subs.append(g.subscribe(
                    s.reward_topic, self.reward_adapter.msg_type(), self._on_reward, SIGNAL_DEPTH,
                    f"reward topic ({self.reward_adapter.adapter_name} adapter)"))
        if s.terminal_topic and g.check(s.terminal_topic, "std_msgs/msg/Bool", "terminal topic") \
                and s.terminal_topic not in g.subscribed:
            from std_msgs.msg import Bool

            self.signal_subs.append(g.subscribe(s.terminal_topic, Bool, self._on_terminal,
                                                SIGNAL_DEPTH, "terminal topic"))
        if s.end_topic:
            actual = g.check(s.end_topic, None, "end topic")
            if actual is not None and s.end_topic not in g.subscribed:
                try:
                    msg_type = import_message(actual)
                except (ImportError, ValueError, AttributeError) as exc:
                    g.report(f"end topic {s.end_topic}", f"end topic '{s.end_topic}' is {actual},"
                             f" which this installation cannot read: {exc}", stops=True)
                else:
                    self.signal_subs.append(g.subscribe(
                        s.end_topic, msg_type, self._on_end_topic, SIGNAL_DEPTH,
                        f"end topic (any message ends the episode, {s.end_topic_kind})"))
        ready = [g.check(key, ad.type_name, "observation topic") for key, ad in self.adapters.items()]
        if self.wired_signals() and all(ready) and not self.obs_subscribed:
            self.obs_subscribed = True
            for i, key in enumerate(self.order):
                g.subscribe(key, self.adapters[key].msg_type(),
                            lambda m, info, k=key, first=(i == 0): self._on_obs(k, m, first, info),
                            SENSOR_DEPTH, "observation topic")
        for topic in g.subscribed:
            g.check_qos(topic, "robot topic")
        g.check(s.action_topic, self.action_adapter.type_name, "action topic", subscribers=True)
        if not self.resets.service_known:
            self.resets.find_service()
        settled = self.wired() is None and not g.problems and self.resets.service_known
        if settled != self._graph_slow:  # slow down once all is well, speed up on a problem
            self._graph_slow = settled
            self.node.destroy_timer(self._graph_timer)
            self._graph_timer = self.node.create_timer(10.0 if settled else 0.5, self._check_graph,
                                                       clock=self.node.steady)

    # -- inputs (the reward and end signals: :class:`RobotSignals`) ----------------------------
    def _on_obs(self, key: str, msg: Any, first: bool, info: Any = None) -> None:
        self._count_lost(key, info)
        self.idle.state()
        if self.node.draining:
            return
        try:
            self.assembler.update(key, msg)
        except ValueError as exc:
            self.node.reject(f"{key}: {exc}", "observation topic")
            return
        self._drain_signals()
        self.fresh = True
        self.last_obs_time = self._now()  # the node's clock, as the resets'
        self.obs_stamp_ns = self._sent_ns(info)
        self.obs_sent_here = self.resets.heard(key, info)
        if self.closing is not None:
            self._close(self.obs_stamp_ns - 1)  # this state was sent after the end: the next start
        if not self.node.started or self.node.prev_ended:
            self.inbox.start(self.obs_stamp_ns)  # signals sent so far are the last episode's
        if first and self.s.rate_hz <= 0:
            wall = time.monotonic()  # the period the latency is held to: the wall's
            if self._last_first:  # the control period is the sensor's: its median interval,
                self._intervals.append(wall - self._last_first)
                self._n_intervals += 1  # taken afresh every 20 messages (not on every step)
                if self._n_intervals % 20 == 0:
                    self.period = float(np.median(self._intervals))
            self._last_first = wall
            self._step()

    # -- steps --------------------------------------------------------------------------------
    def wired_signals(self) -> bool:
        s, g = self.s, self.graph.subscribed
        return s.reward_topic in g and (not s.terminal_topic or s.terminal_topic in g) and \
            (not s.end_topic or s.end_topic in g)

    def wired(self) -> str | None:
        """None when every input is subscribed, else what is still waited for (the reward's and
        the end topic's types come from the graph: no step may go without them)."""
        stop = self.graph.stopping()
        if stop is not None:
            return stop
        if not self.wired_signals():
            return "waiting for publishers of the reward and end topics (their types and QoS)"
        if not self.assembler.ready:
            return f"waiting for the observation topics {self.assembler.missing()}"
        return None

    def _step(self) -> None:
        n = self.node
        if n.draining or not n.active or n._limit_reached():
            return
        wait = self.wired()
        if wait is not None:
            self.idle.waiting(wait)
            return
        if not n._ready():
            n._check_startup()
            self.idle.waiting(n._waiting_for())
            return
        if self.resets.first:  # as an env is reset before its first episode (the robot may be
            self.resets.first = False  # waiting for a reset already)
            self.resets.reset()
            return
        if not self.fresh:
            n.counters.add("no_fresh")  # a control period without a new observation: no step
            return
        self.fresh = False
        x = self.assembler.vector()
        if not n.started or n.prev_ended:
            if self.resets.blocking(self.last_obs_time, self.obs_sent_here):
                n.counters.add("reset_wait")  # before the reset was done (or settled): no start
                self.idle.waiting("waiting for the robot's reset to be done (and settled)")
                return
            if self.end_obs is not None and self.end_obs(x) is not None:
                # still outside the bounds that ended the last episode: not a start
                self.idle.waiting("the robot's state is still outside the bounds that ended the"
                                  " last episode (end_observation): no new episode")
                return
            n.started = True
            n.step_t, n.ep_return, n.prev_ended = 0, 0.0, False
            self._send(x, 0.0, False, False)
            return
        r, end = self._take(self.obs_stamp_ns)  # what was sent up to this observation
        if self.closes_itself and end is not None:
            # the end was sent before this state: the episode closes on its own (its final step
            # carries the last state again) and this state may open the next one
            n.step_t += 1
            self._finish_step(self.last_x, r, end)
            self.inbox.start(self.obs_stamp_ns)
            self.fresh = True
            self._step()
            return
        n.step_t += 1
        if self.end_obs is not None and end is None:
            why = self.end_obs(x)
            if why is not None:
                end = (True, why)
        self._finish_step(x, r, end)

    def _finish_step(self, x: np.ndarray, r: float, end: tuple[bool, str] | None) -> None:
        """Send step ``(episode, step_t)`` with state ``x``, reward ``r`` and end ``end``; close the
        episode if it ended (neutral command, reset)."""
        from ..envs import end_flags

        n = self.node
        term = end is not None and end[0]
        limit = n.env_cfg.max_episode_steps
        trunc = (end is not None and not end[0]) or (not term and limit > 0 and n.step_t >= limit)
        n.ep_return += r
        if term and n.env_cfg.replace_terminal_reward:
            r = n.env_cfg.terminal_reward
        term, trunc = end_flags(n.env_cfg, term, trunc)
        self._send(x, r, term, trunc)
        if term or trunc:
            n._end_episode(term, trunc)
            self.inbox.ended(self.obs_stamp_ns)  # the ends sent so far are this episode's
            self._lost_states = 0
            self.closing = None
            self.neutral("episode end")
            self.resets.reset()

    def _close(self, until_ns: int | None) -> None:
        """A robot that does not publish its final state signalled the end: the episode's final
        step carries the last state again, with the rewards and the end sent up to ``until_ns``
        (the next state's time, or everything when it has not come)."""
        n = self.node
        if not n.started or n.prev_ended or self.last_x is None:
            self.closing = None
            return
        until = until_ns if until_ns is not None else 2**63 - 1
        if not self.inbox.has_end(until):
            if until_ns is None:
                self.closing = None  # the end was taken by a step meanwhile
            return  # else: the end was sent after this state, it closes the episode after it
        r, end = self._take(until)
        self.closing = None
        n.step_t += 1
        self._finish_step(self.last_x, r, end)

    def _send(self, x: np.ndarray, r: float, term: bool, trunc: bool) -> None:
        n = self.node
        key = (n.episode, n.step_t)
        self.step_stamps[key] = (self.obs_stamp_ns, time.time_ns())
        while len(self.step_stamps) > 64:
            self.step_stamps.pop(next(iter(self.step_stamps)))
        self.last_x = x
        self.idle.stepped()
        if not (term or trunc) and self.unanswered_since is None:
            self.unanswered_since = time.monotonic()
        n._publish_step(x.tolist(), r, term, trunc)

    def act(self, key: P.Key, acts: list[int]) -> None:
        n = self.node
        if n.draining:
            return  # shutting down: the neutral command was the last one
        if key != (n.episode, n.step_t):
            n.counters.late += 1
            if key[0] != n.episode or n.prev_ended:
                return  # an action of an episode that is over: the robot stays neutral
        cmd = self._commands.get(tuple(acts))
        if cmd is None:  # each action's message is built once (it never changes)
            cmd = self._commands[tuple(acts)] = self.action_adapter(np.asarray(acts, dtype=np.int64))
        self.cmd_pub.publish(cmd)
        self.last_command = (self._now(), False)
        self.unanswered_since = None
        self.watchdog_fired = False
        stamps = self.step_stamps.pop(key, None)
        if stamps is not None:
            now = time.time_ns()
            self.latency_ms.append((now - stamps[0]) / 1e6)
            self.latency_in_ms.append((stamps[1] - stamps[0]) / 1e6)
            self.latency_loop_ms.append((now - stamps[1]) / 1e6)
            if self.period > 0:
                self.late_flags.append((now - stamps[1]) / 1e9 > self.period)


def build_actions(s: BridgeSettings) -> tuple[Any, Any]:
    """The action adapter (checked, :meth:`BridgeSettings.actions`) and the neutral command."""
    from msg_adapters.ends import neutral_command

    from ..core.params import ParamError

    try:
        adapter = s.actions()
        neutral = neutral_command(yaml_value(s.neutral_action, "neutral_action"), adapter)
    except (ParamError, KeyError, ValueError) as exc:
        raise ValueError(f"action_adapter / neutral_action: {exc}") from None
    return adapter, neutral
