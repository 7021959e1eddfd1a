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
  step limit ``max_episode_steps`` (truncated).  After an end: a neutral command, then a
  ``reset_topic`` message, a ``reset_service`` call (``std_srvs/srv/Empty`` or ``Trigger``) or
  nothing (the robot resets itself); the next episode starts at the first fresh observation
  after the reset (and ``reset_settle`` seconds);
* **commands**: ``action_topic`` through ``action_adapter``; ``neutral_action`` is sent on
  shutdown, when no action has come for ``action_timeout`` (a watchdog), and at each episode end;
* **types from the graph**: each configured topic's type is read from its publishers (the
  action topic's from its subscribers); a configured adapter of another type, or a topic nobody
  publishes after ``topic_timeout``, is one WARN line and a WARN on ``/diagnostics``;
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

from . import protocol as P
from .common import LOOP_QOS, SENSOR_QOS
from .settings import BridgeSettings, yaml_value

LATENCY_WINDOW = 5000
PIPELINE_TOPICS = ("observation", "reward", "episode", "env_info", "action", "spikes", "td_error",
                   "first_layer_spikes", "clustering_info", "actor_critic_info", "clustering_state",
                   "markers")
"""The three nodes' own topics (relative: in the nodes' namespace)."""


class RobotSource:
    """The robot side of ``env_bridge``: observations, reward, ends, resets and commands."""

    def __init__(self, node: Any, s: BridgeSettings) -> None:
        import msg_adapters as ma
        from msg_adapters.ends import ObservationLimits, RewardCondition, StepInbox, neutral_command

        self.node = node
        self.s = s
        node.counters.declare("no_fresh", "neutral", "lost_signals")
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
        aspec = s.action_spec()
        try:
            self.action_adapter = ma.build_action_adapter(aspec["adapter"], **{
                k: v for k, v in aspec.items() if k != "adapter"})
            self.neutral_msg = neutral_command(yaml_value(s.neutral_action, "neutral_action"),
                                               self.action_adapter)
        except (KeyError, ValueError) as exc:
            raise ValueError(f"action_adapter / neutral_action: {exc}") from None
        self.n_actions = [int(n) for n in self.action_adapter.n_actions]
        self._commands: dict[tuple[int, ...], Any] = {}
        self.reward_options = {k: v for k, v in s.reward_spec().items() if k != "adapter"}
        self.reward_adapter: Any = None
        if s.reward_spec().get("adapter"):
            self.reward_adapter = self._build_reward(s.reward_spec()["adapter"])
        self.end_reward = RewardCondition.parse(s.end_reward) if s.end_reward else None
        self.end_obs = ObservationLimits(yaml_value(s.end_observation, "end_observation"), self.names,
                                         self.obs_dim) if s.end_observation else None
        self.inbox = StepInbox()       # rewards and ends, each to the step it was sent with
        self.fresh = False
        self.resetting_until = 0.0     # monotonic: no episode starts before this
        self.reset_pending = False     # a reset service call is out
        self.last_obs_time = 0.0
        self.last_action_time = self._now()
        self.watchdog_fired = False
        self.obs_stamp_ns = 0          # source time of the newest sensor message
        self.step_stamps: dict[P.Key, tuple[int, int]] = {}  # step -> (sensor ns, tick ns)
        self.latency_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)    # sensor -> command
        self.latency_in_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)  # sensor -> this node
        self.latency_loop_ms: deque[float] = deque(maxlen=LATENCY_WINDOW)  # learners' round trip
        self.late_flags: deque[bool] = deque(maxlen=LATENCY_WINDOW)  # command after its period
        self.period = 1.0 / s.rate_hz if s.rate_hz > 0 else 0.0  # else: the sensor's, measured
        self._intervals: deque[float] = deque(maxlen=200)
        self._last_first = 0.0
        self._n_intervals = 0
        self.problems: dict[str, str] = {}  # topic -> what is wrong with it (on /diagnostics)
        self.resolved: set[str] = set()
        self._t0 = time.monotonic()
        self._seq: dict[tuple[str, bytes], int] = {}  # (topic, publisher) -> last sequence number
        # reward and ends first: when they arrive with an observation, the executor handles them
        # before it (subscriptions are served in creation order)
        if self.reward_adapter is not None:
            self._subscribe_reward()
        if s.terminal_topic:
            from std_msgs.msg import Bool

            node.create_subscription(Bool, s.terminal_topic, self._on_terminal, SENSOR_QOS)
        self.end_sub: Any = None
        self.obs_subscribed = False
        self._subscribe_observations()
        self.cmd_pub = node.create_publisher(self.action_adapter.msg_type(), s.action_topic, LOOP_QOS)
        self.reset_pub = None
        if s.reset_topic:
            from std_msgs.msg import Empty

            self.reset_pub = node.create_publisher(Empty, s.reset_topic, LOOP_QOS)
            self._empty = Empty
        self.reset_client: Any = None
        # the graph: every 0.5 s until every configured topic is resolved, then every 10 s (a
        # graph query costs the executor milliseconds: at 200 Hz it would show in the latency)
        self._graph_timer = node.create_timer(0.5, self._check_graph, clock=node.steady)
        self._graph_slow = False
        node.create_timer(min(0.1, s.action_timeout / 4), self._watchdog)
        if s.rate_hz > 0:
            node.create_timer(1.0 / s.rate_hz, self._step)
        if self.neutral_msg is None:
            node.get_logger().info("no neutral command for this action adapter: set neutral_action"
                                   " to stop the robot on shutdown, stalls and episode ends")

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
            "max_episode_steps": self.node.env_cfg.max_episode_steps, "action": s.action_topic,
            "reset_topic": s.reset_topic, "reset_service": s.reset_service}.items() if v}

    # -- the ROS graph: types of the configured topics -------------------------------------------
    def _build_reward(self, name: str) -> Any:
        import msg_adapters as ma

        try:
            return ma.build_reward_adapter(name, **self.reward_options)
        except (KeyError, ValueError) as exc:
            raise ValueError(f"reward_adapter: {exc}") from None

    def _subscribe_reward(self) -> None:
        self.node.create_subscription(self.reward_adapter.msg_type(), self.s.reward_topic,
                                      self._on_reward, SENSOR_QOS)

    def _subscribe_observations(self) -> None:
        """Subscribe to the observation topics once the reward's and the end topic's
        subscriptions exist (their types may come from the graph): the executor serves ready
        subscriptions in creation order, so a reward or end that arrives with an observation is
        taken before the step that observation triggers."""
        if self.obs_subscribed or self.reward_adapter is None or (
                self.s.end_topic and self.end_sub is None):
            return
        self.obs_subscribed = True
        for i, key in enumerate(self.order):
            self.node.create_subscription(
                self.adapters[key].msg_type(), key,
                lambda m, info, k=key, first=(i == 0): self._on_obs(k, m, first, info), SENSOR_QOS)

    def _graph_types(self, topic: str, subscribers: bool = False) -> set[str]:
        n = self.node
        name = n.resolve_topic_name(topic)
        infos = n.get_subscriptions_info_by_topic(name) if subscribers else \
            n.get_publishers_info_by_topic(name)
        return {i.topic_type for i in infos if i.node_name != n.get_name()
                or i.node_namespace != n.get_namespace()}

    def _report(self, key: str, text: str) -> None:
        """One WARN line per problem (``key``: what is wrong where), kept for /diagnostics."""
        if self.problems.get(key) != text:
            self.problems[key] = text
            self.node.get_logger().warning(text)

    def _check(self, topic: str, expected: str | None, role: str, subscribers: bool = False
               ) -> str | None:
        """The graph's type of ``topic`` (None while nobody is there); a mismatch with
        ``expected`` or a silent topic after ``topic_timeout`` is reported once."""
        types = self._graph_types(topic, subscribers)
        late = time.monotonic() - self._t0 > self.s.topic_timeout
        key = f"{role} {topic}"
        if not types:
            if late:
                self._report(key, f"{role} '{topic}': no {'subscriber' if subscribers else 'publisher'}"
                                  f" after {self.s.topic_timeout:g} s")
            return None
        actual = sorted(types)[0]
        if expected is not None and expected not in types:
            self._report(key, f"{role} '{topic}' is {', '.join(sorted(types))} on the ROS graph,"
                              f" but the adapter expects {expected}: nothing will arrive (set the"
                              " adapter that fits the topic's type)")
            return actual
        self.problems.pop(key, None)
        return actual

    def _check_graph(self) -> None:
        import msg_adapters as ma
        from msg_adapters import import_message

        s = self.s
        for key, ad in self.adapters.items():
            self._check(key, ad.type_name, "observation topic")
        if s.reward_topic:
            want = self.reward_adapter.type_name if self.reward_adapter is not None else None
            actual = self._check(s.reward_topic, want, "reward topic")
            if self.reward_adapter is None and actual is not None:
                try:
                    self.reward_adapter = ma.build_reward_adapter(actual, **self.reward_options)
                except (KeyError, ValueError) as exc:
                    self._report(f"reward topic {s.reward_topic}", f"reward topic"
                                 f" '{s.reward_topic}' is {actual}: no reward adapter reads it ({exc})")
                else:
                    self._subscribe_reward()
                    self.node.get_logger().info(f"reward topic '{s.reward_topic}': {actual},"
                                                f" read by the {self.reward_adapter.adapter_name}"
                                                " adapter")
        if s.terminal_topic:
            self._check(s.terminal_topic, "std_msgs/msg/Bool", "terminal topic")
        if s.end_topic:
            actual = self._check(s.end_topic, None, "end topic")
            if self.end_sub is None and actual is not None:
                try:
                    msg_type = import_message(actual)
                except (ImportError, ValueError, AttributeError) as exc:
                    self._report(f"end topic {s.end_topic}", f"end topic '{s.end_topic}' is"
                                 f" {actual}, which this installation cannot read: {exc}")
                else:  # an end must not be lost: reliable if its publishers are
                    self.end_sub = self.node.create_subscription(
                        msg_type, s.end_topic, self._on_end_topic, self._event_qos(s.end_topic))
                    self.node.get_logger().info(f"end topic '{s.end_topic}': {actual}; any message"
                                                f" ends the episode ({s.end_topic_kind})")
        self._subscribe_observations()
        self._check(s.action_topic, self.action_adapter.type_name, "action topic", subscribers=True)
        if s.reset_service and self.reset_client is None:
            self._find_reset_service()
        settled = self.wired() is None and not self.problems and (
            not s.reset_service or self.reset_client is not None)
        if settled != self._graph_slow:  # slow down once all is well, speed up on a problem
            self._graph_slow = settled
            self.node.destroy_timer(self._graph_timer)
            self._graph_timer = self.node.create_timer(10.0 if settled else 0.5, self._check_graph,
                                                       clock=self.node.steady)

    def _event_qos(self, topic: str) -> Any:
        """QoS for an event topic: reliable, depth 10, when every publisher is reliable (a
        reliable subscription would not match a best-effort publisher), else sensor-data QoS."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        n = self.node
        infos = n.get_publishers_info_by_topic(n.resolve_topic_name(topic))
        if infos and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos):
            return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        return SENSOR_QOS

    def _find_reset_service(self) -> None:
        s, n = self.s, self.node
        name = n.resolve_service_name(s.reset_service)
        types = {t for svc, ts in n.get_service_names_and_types() if svc == name for t in ts}
        known = {"std_srvs/srv/Empty", "std_srvs/srv/Trigger"}
        if not types:
            if time.monotonic() - self._t0 > s.topic_timeout:
                self._report(f"reset service {s.reset_service}", f"reset service"
                             f" '{s.reset_service}': nobody offers it after {s.topic_timeout:g} s")
            return
        usable = sorted(types & known)
        if not usable:
            self._report(f"reset service {s.reset_service}", f"reset service"
                         f" '{s.reset_service}' is {', '.join(sorted(types))}; a reset service"
                         " must be std_srvs/srv/Empty or Trigger")
            return
        from msg_adapters import import_message

        self.problems.pop(f"reset service {s.reset_service}", None)
        self.reset_client = n.create_client(import_message(usable[0]), s.reset_service)
        self._reset_request = self.reset_client.srv_type.Request

    # -- inputs -------------------------------------------------------------------------------
    @staticmethod
    def _sent_ns(info: Any) -> int:
        """When the robot sent the message (its source time; else: now, on arrival)."""
        stamp = info.get("source_timestamp") if info else None
        return int(stamp) if stamp else time.time_ns()

    def _on_reward(self, msg: Any, info: Any = None) -> None:
        self._count_lost(self.s.reward_topic, info, "lost_signals")
        try:
            r = self.reward_adapter(msg)
        except ValueError as exc:
            self.node.reject(f"reward: {exc}")
            return
        end = (True, str(self.end_reward)) if self.end_reward is not None and \
            self.end_reward(r) else None
        self._keep(info, r, end)

    def _on_terminal(self, msg: Any, info: Any = None) -> None:
        self._count_lost(self.s.terminal_topic, info, "lost_signals")
        if bool(msg.data):
            self._keep(info, 0.0, (True, f"{self.s.terminal_topic} is true"))

    def _on_end_topic(self, msg: Any, info: Any = None) -> None:
        self._keep(info, 0.0, (self.s.end_topic_kind == "terminated",
                               f"a message on {self.s.end_topic}"))

    def _keep(self, info: Any, reward: float, end: tuple[bool, str] | None) -> None:
        """Into the inbox, by the time it was sent; a signal it had no room for is counted
        ``lost_signals`` and said (throttled)."""
        before = self.inbox.dropped
        self.inbox.add(self._sent_ns(info), reward, end)
        if self.inbox.dropped > before:
            self.node.counters.add("lost_signals", self.inbox.dropped - before)
            self.node.warn(f"{self.inbox.capacity} rewards/ends wait for an observation to take"
                           " them: the oldest dropped (no observation arrives?)")

    def _count_lost(self, key: str, info: Any, counter: str = "lost") -> None:
        """Messages of topic ``key`` this node never got (overwritten in its sensor-data queue of
        depth 5 while it was busy, or lost): gaps in the publisher's sequence numbers, counted
        ``lost`` for the observation topics, ``lost_signals`` for the reward and terminal ones
        (with those the inbox had no room for, :meth:`_keep`)."""
        seq = info.get("publication_sequence_number") if info else None
        if not seq:
            return  # the middleware does not number its messages
        gid = (info.get("publisher_gid") or {}).get("data", b"")
        last = self._seq.get((key, gid))
        if last is not None and seq > last + 1:
            self.node.counters.add(counter, seq - last - 1)
        self._seq[(key, gid)] = seq

    def _on_obs(self, key: str, msg: Any, first: bool, info: Any = None) -> None:
        self._count_lost(key, info)
        try:
            self.assembler.update(key, msg)
        except ValueError as exc:
            self.node.reject(f"{key}: {exc}")
            return
        self.fresh = True
        self.last_obs_time = time.monotonic()
        self.obs_stamp_ns = self._sent_ns(info)
        if not self.node.started or self.node.prev_ended:
            self.inbox.start(self.obs_stamp_ns)  # signals sent so far are the last episode's
        if first and self.s.rate_hz <= 0:
            if self._last_first:  # the control period is the sensor's: its median interval,
                self._intervals.append(self.last_obs_time - self._last_first)
                self._n_intervals += 1  # taken afresh every 20 messages (not on every step)
                if self._n_intervals % 20 == 0:
                    self.period = float(np.median(self._intervals))
            self._last_first = self.last_obs_time
            self._step()

    # -- steps --------------------------------------------------------------------------------
    def wired(self) -> str | None:
        """None when every input is subscribed, else what is still waited for (the reward's and
        the end topic's types come from the graph: no step may go without them)."""
        if self.reward_adapter is None:
            return f"waiting for a publisher of the reward topic '{self.s.reward_topic}' (its type)"
        if self.s.end_topic and self.end_sub is None:
            return f"waiting for a publisher of the end topic '{self.s.end_topic}' (its type)"
        if not self.assembler.ready:
            return f"waiting for the observation topics {self.assembler.missing()}"
        return None

    def _step(self) -> None:
        n = self.node
        n.take_pending()
        if self.wired() is not None or n._limit_reached():
            return
        if not n._ready():
            n._check_startup()
            return
        if not self.fresh:
            n.counters.add("no_fresh")  # a control period without a new observation: no step
            return
        self.fresh = False
        x = self.assembler.vector()
        if not n.started or n.prev_ended:
            if time.monotonic() < self.resetting_until or self.reset_pending or \
                    self.last_obs_time < self.resetting_until:
                return  # the reset is not done: wait for a fresh observation after it
            if self.end_obs is not None and self.end_obs(x) is not None:
                return  # still outside the bounds that ended the last episode: not a start
            n.started = True
            n.step_t, n.ep_return, n.prev_ended = 0, 0.0, False
            self.last_action_time = self._now()  # the watchdog counts from the episode's start
            self._stamp((n.episode, 0))
            n._publish_step(x.tolist(), 0.0, False, False)
            return
        n.step_t += 1
        r, end = self.inbox.take(self.obs_stamp_ns)  # what was sent up to this observation
        if self.end_obs is not None and end is None:
            why = self.end_obs(x)
            if why is not None:
                end = (True, why)
        term = end is not None and end[0]
        limit = n.env_cfg.max_episode_steps
        trunc = (end is not None and not end[0]) or (not term and limit > 0 and n.step_t >= limit)
        n.ep_return += r
        if term and n.env_cfg.replace_terminal_reward:
            r = n.env_cfg.terminal_reward
        from ..envs import end_flags

        term, trunc = end_flags(n.env_cfg, term, trunc)
        self._stamp((n.episode, n.step_t))
        n._publish_step(x.tolist(), r, term, trunc)
        if term or trunc:
            n._end_episode(term, trunc)
            self.neutral("episode end")
            self._reset()

    def _stamp(self, key: P.Key) -> None:
        self.step_stamps[key] = (self.obs_stamp_ns, time.time_ns())
        while len(self.step_stamps) > 64:
            self.step_stamps.pop(next(iter(self.step_stamps)))

    def _reset(self) -> None:
        self.resetting_until = time.monotonic() + self.s.reset_settle
        if self.reset_pub is not None:
            self.reset_pub.publish(self._empty())
        elif self.reset_client is not None:
            if not self.reset_client.service_is_ready():
                self.node.warn(f"reset service '{self.s.reset_service}' is not ready; the next"
                               " episode starts without a reset")
                return
            self.reset_pending = True
            future = self.reset_client.call_async(self._reset_request())
            future.add_done_callback(self._reset_done)

    def _reset_done(self, future: Any) -> None:
        self.reset_pending = False
        self.resetting_until = time.monotonic() + self.s.reset_settle
        result = future.result()
        if result is not None and hasattr(result, "success") and not result.success:
            self.node.warn(f"reset service '{self.s.reset_service}' says: {result.message}")

    def act(self, key: P.Key, acts: list[int]) -> None:
        n = self.node
        if key != (n.episode, n.step_t):
            n.counters.late += 1
            if key[0] != n.episode or n.prev_ended:
                return  # an action of an episode that is over: the robot stays neutral
        cmd = self._commands.get(tuple(acts))
        if cmd is None:  # each action's message is built once (it never changes)
            cmd = self._commands[tuple(acts)] = self.action_adapter(np.asarray(acts, dtype=np.int64))
        self.cmd_pub.publish(cmd)
        self.last_action_time = self._now()
        self.watchdog_fired = False
        stamps = self.step_stamps.pop(key, None)
        if stamps is not None:
            now = time.time_ns()
            self.latency_ms.append((now - stamps[0]) / 1e6)
            self.latency_in_ms.append((stamps[1] - stamps[0]) / 1e6)
            self.latency_loop_ms.append((now - stamps[1]) / 1e6)
            if self.period > 0:
                self.late_flags.append((now - stamps[1]) / 1e9 > self.period)

    # -- safety ---------------------------------------------------------------------------------
    def _now(self) -> float:
        """Seconds on the node's clock (sim time with use_sim_time)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def neutral(self, why: str) -> None:
        """Publish the neutral command (if there is one)."""
        if self.neutral_msg is not None:
            self.cmd_pub.publish(self.neutral_msg)
            self.node.counters.add("neutral")
            self.node.get_logger().debug(f"neutral command ({why})")

    def _watchdog(self) -> None:
        """No action for ``action_timeout`` while an episode runs: stop the robot (once)."""
        n = self.node
        if not n.started or n.prev_ended or self.watchdog_fired:
            return
        if self._now() - self.last_action_time > self.s.action_timeout:
            self.watchdog_fired = True
            self.neutral("watchdog")
            n.warn(f"no action for {self.s.action_timeout:g} s: sent the neutral command (is"
                   " actor_critic running?)", period=10.0)

    def status(self, level: int, msg: str, extra: dict[str, Any]) -> tuple[int, str]:
        for name, window in (("latency", self.latency_ms), ("latency_in", self.latency_in_ms),
                             ("latency_loop", self.latency_loop_ms)):
            lat = np.asarray(window) if window else np.zeros(1)
            extra[f"{name}_p50_ms"] = float(np.percentile(lat, 50))
            extra[f"{name}_p99_ms"] = float(np.percentile(lat, 99))
        extra.update(late_share=float(np.mean(self.late_flags)) if self.late_flags else 0.0,
                     control_period_ms=self.period * 1e3, watchdog=self.watchdog_fired)
        for key, text in self.problems.items():
            extra[f"problem: {key}"] = text
        if self.problems:
            return max(level, 1), next(iter(self.problems.values()))
        waiting = self.wired()
        if waiting is not None:
            return max(level, 1), waiting
        if self.watchdog_fired:
            return max(level, 1), f"no action for {self.s.action_timeout:g} s: robot stopped"
        return level, msg
