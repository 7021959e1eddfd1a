"""The nodes' own (non-learning) settings, without ROS: timing, robot wiring, checkpoints.

Each node's ROS parameters are the fields of its learning dataclass (``EnvConfig``,
``ClusteringConfig``, ``ActorCriticConfig``) plus one of the classes here; all are declared with
the description and range of their :func:`~feast_rl_ros.core.params.param` field, and preset
files may set them like any other key (``/**:`` sets the shared ones for all three nodes).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..core.params import ParamError, param

TIMINGS = ("lock_step", "free_running")
EXECUTORS = ("single_threaded", "events")


@dataclass
class NodeSettings:
    """Settings every node of the pipeline has."""

    timing: str = param("lock_step", "lock_step: each step waits for the previous one to finish, so a"
                        " seeded run equals the in-process run; free_running: act on each message as"
                        " it arrives (robots)", choices=TIMINGS, live=False)
    checkpoint_path: str = param("", "state file (.npz): restored at start if it exists, written on"
                                 " shutdown, every checkpoint_every episodes and by the 'save' service"
                                 " ('' = none)", live=False)
    checkpoint_every: int = param(0, "also save every this many episodes (0: only on shutdown and on"
                                  " request)", low=0, high=10**9)
    autostart: bool = param(True, "configure and activate the (lifecycle) node at start; false:"
                            " it waits unconfigured for the transitions (ros2 lifecycle set"
                            " <node> configure, then activate)", live=False)
    diagnostics_period: float = param(1.0, "seconds between status messages on /diagnostics",
                                      low=0.05, high=3600.0, live=False)
    executor: str = param("single_threaded", "rclpy executor: single_threaded (events, rclpy's"
                          " EventsExecutor, is refused: it passes no MessageInfo, so a node could not"
                          " tell its peers' messages from anyone else's)", choices=EXECUTORS,
                          live=False)
    run_id: int = param(0, "the run this node takes part in (every loop message carries it; a"
                        " message of another run is refused and counted 'foreign'); 0:"
                        " env_bridge draws one (or keeps its checkpoint's), the learners follow the"
                        " first valid env_info", low=0, high=10**9 - 1, live=False)
    peer_timeout: float = param(5.0, "seconds a peer (the env_bridge, clustering or actor_critic"
                                " process this node takes messages from) may send nothing before a"
                                " new process in its role replaces it (a restart); while it still"
                                " sends, a second one is an ERROR and is not followed; a peer that"
                                " leaves the ROS graph is replaced at once", low=0.5, high=3600.0,
                                live=False)

    def validate(self) -> None:
        if self.executor == "events":
            raise ParamError("executor 'events': rclpy's EventsExecutor passes no MessageInfo to"
                             " callbacks, and the nodes need each message's sender to take loop"
                             " messages only from their own peers; use 'single_threaded'")


@dataclass
class BridgeSettings(NodeSettings):
    """``env_bridge``: where observations come from and how steps are timed."""

    source: str = param("gym", "gym: step the gymnasium env of env_id; topics: assemble observations"
                        " from robot topics (observation_topics, reward_topic, ...)",
                        choices=("gym", "topics"), live=False)
    max_episodes: int = param(0, "stop stepping after this many episodes (0: run until shut down)",
                              low=0, high=10**9)
    action_timeout: float = param(2.0, "lock_step: seconds without the action for the current step"
                                  " before the observation is sent again (recovers from a lost"
                                  " message or a restarted node)", low=0.01, high=3600.0)
    rate_hz: float = param(50.0, "free_running: steps per second (source topics: 0 = one step per"
                           " message of the first observation topic)", low=0.0, high=100000.0,
                           live=False)
    observation_topics: str = param("", "source topics: YAML list of {topic, adapter, ...adapter"
                                    " options}, concatenated in this order, e.g. [{topic: joint_states,"
                                    " adapter: joint_state, joints: [slider], fields: [position]}]",
                                    live=False)
    reward_topic: str = param("", "source topics: the reward topic", live=False)
    reward_adapter: str = param("", "source topics: the reward adapter, a name (float32, float64,"
                                " int32, int64) or a YAML mapping {adapter, scale, offset, nonfinite};"
                                " '' or no 'adapter': from the topic's type on the ROS graph",
                                live=False)
    terminal_topic: str = param("", "source topics: std_msgs/Bool topic; true ends the episode as"
                                " terminated", live=False)
    end_topic: str = param("", "source topics: any message on this topic, of any type (read from the"
                           " ROS graph), ends the episode, e.g. an Int32 'episode finished'",
                           live=False)
    end_topic_kind: str = param("terminated", "how an end_topic message ends the episode",
                                choices=("terminated", "truncated"), live=False)
    end_reward: str = param("", "source topics: a reward condition that ends the episode as"
                            " terminated, e.g. '== 0' or '<= -1'", live=False)
    final_state: str = param("published", "source topics: published: the robot publishes the state"
                             " an episode ends in (its end comes with or before that state, and"
                             " ends the episode there); not_published: the robot signals the end"
                             " (reward, Bool, end_topic) and then publishes its next start state,"
                             " so an end signal closes the episode on its own (its final step"
                             " carries the last state again) and the next state starts the next"
                             " episode", choices=("published", "not_published"), live=False)
    end_observation: str = param("", "source topics: YAML list of {dim, low, high}; an observation"
                                 " dimension (by name, e.g. pole_hinge.position, or index) leaving"
                                 " [low, high] ends the episode as terminated", live=False)
    action_topic: str = param("", "source topics: topic the robot's commands go to", live=False)
    n_actions: list = param([], "source topics: the actions per group the learner chooses from"
                            " (e.g. [2]); the action adapter must give exactly these (a table's"
                            " rows); [] = what the adapter gives (at least 2 per group)", low=2,
                            high=100000, live=False)
    action_adapter: str = param("", "source topics: YAML mapping {adapter, ...options} of the action"
                                " adapter, e.g. {adapter: int32, n_actions: 2} or {adapter: twist_table,"
                                " table: [[0.2, 0.0], [0.0, 0.5]]}", live=False)
    neutral_action: str = param("", "source topics: the command that stops the robot (on shutdown,"
                                " when no action came for action_timeout, at each episode end): ''"
                                " = a zero Twist for twist_table, none otherwise; 'zero', 'none',"
                                " action indices [1] or message fields {data: 1}", live=False)
    reset_topic: str = param("", "source topics: std_msgs/Empty published when an episode ends ('' ="
                             " none)", live=False)
    reset_service: str = param("", "source topics: a std_srvs/srv/Empty or Trigger service called"
                               " when an episode ends ('' = none: the robot resets itself)",
                               live=False)
    reset_settle: float = param(0.0, "source topics: seconds after the reset before an observation"
                                " may start the next episode", low=0.0, high=3600.0, live=False)
    reset_timeout: float = param(5.0, "source topics: seconds a reset service may take to answer (or"
                                 " a reset topic may go without a subscriber) before it is called"
                                 " (published) again, with a WARN and on /diagnostics; no episode"
                                 " starts before the reset is done", low=0.1, high=3600.0,
                                 live=False)
    topic_timeout: float = param(10.0, "source topics: a configured topic or service with no peer"
                                 " (or of another type) this long after start is reported (WARN,"
                                 " /diagnostics)", low=0.1, high=3600.0, live=False)
    startup_timeout: float = param(30.0, "seconds to wait for the learners of this run before one"
                                   " line says who is missing (the first observation waits for"
                                   " them either way)", low=0.1, high=86400.0, live=False)

    def validate(self) -> None:
        super().validate()
        if self.source == "topics":
            if self.timing != "free_running":
                raise ParamError("source 'topics' needs timing 'free_running' (a robot does not wait"
                                 " for the learner)")
            if self.checkpoint_path:
                raise ParamError("'checkpoint_path' with source 'topics': a robot's bridge has"
                                 " nothing to save (the robot keeps its own state; what was"
                                 " learned is in the learners' checkpoint_path): remove it")
            self.observation_specs()
            self.actions()
            self.reward_spec()
            if self.end_reward:
                from msg_adapters.ends import RewardCondition

                try:
                    RewardCondition.parse(self.end_reward)
                except ValueError as exc:
                    raise ParamError(f"'end_reward': {exc}") from None
            if self.end_observation:
                spec = yaml_value(self.end_observation, "end_observation")
                if not isinstance(spec, list) or not spec:
                    raise ParamError("'end_observation' must be a YAML list of {dim, low, high}")
            if self.reset_topic and self.reset_service:
                raise ParamError("set 'reset_topic' or 'reset_service', not both")
        elif self.timing == "free_running" and self.rate_hz <= 0:
            raise ParamError("timing 'free_running' with source 'gym' needs rate_hz > 0")

    def observation_specs(self) -> list[dict[str, Any]]:
        specs = yaml_value(self.observation_topics, "observation_topics")
        if not isinstance(specs, list) or not specs:
            raise ParamError("'observation_topics' must be a non-empty YAML list of {topic, adapter,"
                             " ...options}")
        for i, s in enumerate(specs):
            if not isinstance(s, dict) or not isinstance(s.get("topic"), str) or \
                    not isinstance(s.get("adapter"), str):
                raise ParamError(f"'observation_topics'[{i}] must be a mapping with 'topic' and"
                                 f" 'adapter', got {str(s)[:80]}")
        if not self.reward_topic:
            raise ParamError("source 'topics' needs 'reward_topic'")
        return specs

    def reward_spec(self) -> dict[str, Any]:
        """The reward adapter as a mapping (``adapter`` may be missing: from the graph)."""
        text = self.reward_adapter.strip()
        if not text:
            return {}
        spec = yaml_value(text, "reward_adapter")
        if isinstance(spec, str):
            return {"adapter": spec}
        if not isinstance(spec, dict):
            raise ParamError("'reward_adapter' must be a name or a YAML mapping {adapter, scale,"
                             " offset, nonfinite}")
        return spec

    def actions(self) -> Any:
        """The action adapter of ``action_adapter`` (no message package needed), its actions
        checked: ``n_actions`` when given (a table's rows), and at least two per group."""
        import msg_adapters as ma

        spec = self.action_spec()
        try:
            adapter = ma.build_action_adapter(spec["adapter"], **{
                k: v for k, v in spec.items() if k != "adapter"})
        except (KeyError, ValueError) as exc:
            raise ParamError(f"action_adapter: {exc}") from None
        got = [int(n) for n in adapter.n_actions]
        want = [int(n) for n in self.n_actions]
        rows = " (the table's rows)" if getattr(adapter, "adapter_name", "") == "twist_table" else ""
        if want and got != want:
            raise ParamError(f"action_adapter gives actions {got}{rows}, but n_actions is {want}")
        if any(n < 2 for n in got):
            raise ParamError(f"action_adapter gives actions {got}{rows}: a group of one action"
                             " leaves the learner no choice")
        return adapter

    def action_spec(self) -> dict[str, Any]:
        spec = yaml_value(self.action_adapter, "action_adapter")
        if not isinstance(spec, dict) or not isinstance(spec.get("adapter"), str):
            raise ParamError("'action_adapter' must be a YAML mapping {adapter, ...options}")
        if not self.action_topic:
            raise ParamError("source 'topics' needs 'action_topic'")
        return spec


@dataclass
class LearnerSettings(NodeSettings):
    """What the two learning nodes share."""

    learning: bool = param(True, "false: nothing is learned (no weight, threshold, trace or schedule"
                           " changes) and actions are greedy, to deploy what was learned; true again"
                           " resumes from the state as it was")


@dataclass
class ClusteringNodeSettings(LearnerSettings):
    """``clustering``: what it shows of its layers."""

    state_period: float = param(2.0, "seconds between layer-state and marker messages (0: never)",
                                low=0.0, high=3600.0, live=False)
    marker_dims: list = param([0, 1], "two or three observation dimensions the neuron markers are"
                              " drawn over", low=0, high=10**6)
    out_of_range: str = param("clip", "an observation more than out_of_range_margin range widths"
                              " outside [obs_low, obs_high] (a sensor glitch): clip it to the bounds"
                              " and learn from it, or reject it (nothing learned; free_running"
                              " only: a lock-step step cannot be skipped); counted out_of_range",
                              choices=("clip", "reject"))
    out_of_range_margin: float = param(1.0, "how far outside [obs_low, obs_high], in range widths,"
                                       " an observation counts as out of range (inside the margin"
                                       " eq. 1's scaling clips it silently)", low=0.0, high=1e6)

    def validate(self) -> None:
        super().validate()
        if len(self.marker_dims) not in (2, 3):
            raise ParamError(f"'marker_dims' needs 2 or 3 dimensions, got {self.marker_dims}")
        if self.out_of_range == "reject" and self.timing == "lock_step":
            raise ParamError("'out_of_range: reject' needs timing 'free_running' (in lock-step the"
                             " bridge would send the rejected step again and again); use 'clip'")


@dataclass
class ActorCriticNodeSettings(LearnerSettings):
    """``actor_critic``: bounds on what it learns from."""

    reward_limit: float = param(1e6, "a reward of larger magnitude is refused (counted 'rejected'):"
                                " a sensor or driver fault, not something to learn", low=0.0,
                                high=1e300)
    value_limit: float = param(1e9, "critic or actor weights of larger magnitude are reported as a"
                               " diverging learner (a WARN and /diagnostics), e.g. critic_lr too"
                               " high with gamma 1", low=0.0, high=1e300)


def yaml_value(text: str, name: str) -> Any:
    """A YAML-valued parameter, read by the one parameter reader's rules."""
    from ..params_file import parse_yaml

    return parse_yaml(text, f"'{name}'", flat_lists=False) if text else None


NODE_SETTINGS: dict[str, type] = {
    "env_bridge": BridgeSettings,
    "clustering": ClusteringNodeSettings,
    "actor_critic": ActorCriticNodeSettings,
}


def settings_table() -> str:
    """The nodes' own parameters as a markdown table (docs/ros.md's generated block)."""
    from ..core.params import field_default, param_fields

    rows = ["| parameter | node | default | meaning |", "| --- | --- | --- | --- |"]
    seen: dict[str, list[str]] = {}
    docs: dict[str, tuple[str, str]] = {}
    for node, cls in NODE_SETTINGS.items():
        for name, (f, info) in param_fields(cls).items():
            seen.setdefault(name, []).append(node)
            ro = "" if info.live else " (read-only)"
            docs[name] = (repr(field_default(f)), info.doc.replace("|", "/") + ro)
    for name, nodes in seen.items():
        where = "all three" if len(nodes) == 3 else ", ".join(nodes)
        default, doc = docs[name]
        rows.append(f"| `{name}` | {where} | `{default}` | {doc} |")
    return "\n".join(rows) + "\n"
