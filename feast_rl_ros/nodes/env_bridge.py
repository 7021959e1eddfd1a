"""``env_bridge``: the environment side of the pipeline (a gymnasium env, or a robot's topics).

Publishes ``observation``, ``reward`` and ``episode`` (see :mod:`feast_rl_ros.nodes.protocol`) and
``env_info`` (latched JSON: the run id, observation size, names and bounds, actions per group);
subscribes to ``action`` and to the learners' latched ``clustering_info`` and
``actor_critic_info``: the first observation goes out once both learners are ready for this run
(no time-out while they start; after ``startup_timeout`` one line says who is missing).

* ``timing: lock_step`` (default): the env is stepped only when the action for the current step
  has arrived.  Without it for ``action_timeout`` seconds the observation and reward of the step
  are sent again (logged); the learners answer a repeated step by repeating their output, so a
  lost message or a restarted learner node costs one timeout and nothing else.  With every seed
  the same, the episodes equal those of ``feast-rl train --seeds 1``: the env is reset with
  ``seed`` at the first episode and without a seed afterwards, exactly as the in-process runner.
* ``timing: free_running``: ``rate_hz`` steps per second on the latest action (late actions
  counted), on the node's clock (``use_sim_time`` follows ``/clock``).
* ``source: topics``: a robot's topics (:mod:`feast_rl_ros.nodes.robot`).
"""

from __future__ import annotations

import json
import random
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.checkpoint import CheckpointError, load_with_fallback, save_arrays
from ..core.checkpoint import exists as checkpoint_exists
from ..envs import (
    EnvConfig,
    action_sizes,
    end_flags,
    finite_bounds,
    observation_dim,
    to_env_action,
)
from ..settings.nodes import BridgeSettings
from . import protocol as P
from .common import (
    EPISODE_QOS,
    LATCHED_QOS,
    LOOP_QOS,
    Codec,
    LearnerNode,
    floats,
    layout,
    run,
)
from .peers import label_of, named, printable, show

STALL_RESENDS = 3
"""Lock-step: after this many re-sends of one step without its action the loop is reported
stalled (an ERROR on the log and on /diagnostics) until the action comes."""


class EnvBridge(LearnerNode):
    NODE = "env_bridge"
    ROLE = "env_bridge"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE, **kwargs)

        self.env_cfg: EnvConfig = self.declare_config("env_cfg", EnvConfig)
        self.settings: BridgeSettings = self.declare_config("settings", BridgeSettings)
        self.start_params()
        self.start_lifecycle()

    def configure(self) -> None:
        """The *configure* transition: publishers, subscriptions, timers, the checkpoint."""
        from std_msgs.msg import Float64MultiArray, Int64MultiArray, String

        s = self.settings
        self.lock_step = s.timing == "lock_step"
        self.counters.declare("lost", "restarts")
        self.obs_pub = self.create_publisher(Float64MultiArray, "observation", LOOP_QOS)
        self.reward_pub = self.create_publisher(Float64MultiArray, "reward", LOOP_QOS)
        self.episode_pub = self.create_publisher(Float64MultiArray, "episode", EPISODE_QOS)
        self.info_pub = self.create_publisher(String, "env_info", LATCHED_QOS)
        self.subscribe_loop(Int64MultiArray, "action", "actor_critic", self._on_action)
        self._early_infos: dict[str, tuple[str, bytes]] = {}
        self._reannounced = 0.0  # when env_info was last re-sent to learners that follow another
        self.elsewhere: dict[str, str] = {}  # learners of this run that follow another bridge
        for peer in ("clustering", "actor_critic"):
            self.subscribe_info(peer, self._peer_callback(peer))
        # The TD error tells when an episode's last step was learned; for all but the run's last
        # episode the next action says so too, so the subscription exists only near the end
        # (a subscription costs a message per step).
        self.td_sub: Any = None
        self._F64 = Float64MultiArray
        self.unlearned: dict[int, tuple[int, Any]] = {}  # lock-step: ended episodes -> (length, msg)
        self.env: Any = None
        self.robot: Any = None
        self.episode = 0           # index of the current episode
        self.step_t = 0            # step within it
        self.ep_return = 0.0
        self.prev_ended = False
        self.started = False
        self.awaiting: P.Key | None = None  # lock-step: the step whose action we wait for
        self.deadline = 0.0
        self.last_sent: tuple[Any, Any] | None = None
        self.last_final: tuple[Any, Any] | None = None  # an episode's final step, until learned
        self.awaiting_since = 0.0
        self.resends = 0            # lock-step: re-sends of the step waited for, since its action
        self.stalled_said = False
        self.latest_action: tuple[P.Key, list[int]] | None = None
        self.episodes_done = 0
        self.lengths: list[int] = []
        self._env_rng: dict | None = None  # env RNG state at the last episode boundary
        self._resumed = False
        self._boundary_episode = 0
        self._t_start = time.monotonic()
        self._startup_warned = False
        self.run_id = s.run_id
        if s.source == "gym":
            from ..clitools import checked_env
            from ..dims import gym_names

            self.env = checked_env(self.env_cfg)
            self.obs_dim = observation_dim(self.env.observation_space)
            self.n_actions = action_sizes(self.env.action_space)
            bounds = finite_bounds(self.env.observation_space)
            names: list[str] | None = gym_names(self.env_cfg.env_id, self.obs_dim)
        else:
            from .robot import RobotSource

            self.robot = RobotSource(self, s)
            self.obs_dim, self.n_actions = self.robot.obs_dim, self.robot.n_actions
            bounds, names = self.robot.bounds, self.robot.names
        self._c_obs = Codec(Float64MultiArray, P.OBSERVATION.format(self.obs_dim), 5 + self.obs_dim)
        self._c_rew = Codec(Float64MultiArray, P.REWARD, 6)
        self._c_td = Codec(Float64MultiArray, P.TD_ERROR, 4)
        self._c_act = Codec(Int64MultiArray, P.ACTION.format(len(self.n_actions)), 3 + len(self.n_actions))
        self._lay_ep = layout(P.EPISODE, 6)
        self._restore()
        if not self.run_id:
            self.run_id = random.SystemRandom().randrange(1, P.RUN_ID_LIMIT)
        info = {"run": self.run_id, "env_id": self.env_cfg.env_id if self.env is not None else "topics",
                "obs_dim": self.obs_dim, "n_actions": self.n_actions,
                "obs_low": bounds[0] if bounds else None, "obs_high": bounds[1] if bounds else None,
                "obs_names": names, "timing": s.timing}
        if self.robot is not None:
            info["topics"] = self.robot.topics()
        self.info = info
        self.info_pub.publish(self.info_doc(info))
        if self.robot is None:
            period = 0.02 if self.lock_step else 1.0 / s.rate_hz
            self.create_timer(period, self._tick, clock=self.steady if self.lock_step else None)
        self.start_common(s)
        dims = ", ".join(f"x[{i}] {n}" for i, n in enumerate(names)) if names else \
            f"{self.obs_dim} dimensions"
        self.get_logger().info(
            f"run {self.run_id}: {info['env_id']}: observation {dims}; actions {self.n_actions},"
            f" {s.timing}" + (f", resuming at episode {self.episode}" if self._resumed else ""))

    # -- peers -----------------------------------------------------------------------------------
    def settings_changed(self, attrs: set[str]) -> None:
        """A live change is read where it is used; the robot's watchdog also retimes itself."""
        if self.robot is not None:
            self.robot.settings_changed()

    def _peer_callback(self, peer: str) -> Any:
        def on_info(text: str, instance: bytes) -> None:
            self._on_peer_info(peer, text, instance)
        return on_info

    def _on_peer_info(self, peer: str, text: str, instance: bytes) -> None:
        what = f"{peer}_info"
        r, _ = P.decode_stage_info(text, what)
        if r != self.run_id:
            raise P.ForeignRun(f"{what} of run {r}; this is run {self.run_id}")
        if not self.instance:  # who this bridge is comes with its own env_info, in a moment
            self._early_infos[peer] = (text, instance)
            return
        doc = json.loads(text)
        if doc.get("bridge") != show(self.instance):
            # a learner of this run that follows another bridge: not this one's peer
            self.elsewhere[peer] = (f"{label_of(doc, peer)} follows another env_bridge (instance"
                                    f" {printable(str(doc.get('bridge')), 40)})")
            if self.peers.instance(peer) == instance:
                self.peers.unbind(peer)
            self._reannounce()
            return
        self.elsewhere.pop(peer, None)
        self.offer_peer(peer, instance, doc)

    def _reannounce(self) -> None:
        """Jazzy: learners follow the newest env_info they got (no sender is named); while a
        learner of this run follows another bridge, this one's env_info goes out again once per
        peer_timeout (from the diagnostics period too: the learners say nothing new once that
        bridge has stopped), so they come back to it when the other one is gone."""
        if not named(self.instance) and self.elsewhere and \
                time.monotonic() - self._reannounced > self.peers.timeout:
            self._reannounced = time.monotonic()
            self.info_pub.publish(self.info_doc(self.info))

    def own_instance_known(self) -> None:
        early, self._early_infos = self._early_infos, {}
        for peer, (text, instance) in early.items():
            self._survive(f"{peer}_info", self._on_peer_info, peer, text, instance)

    def _ready(self) -> bool:
        """The learners of this run are up (their infos came) and subscribed to the loop."""
        return all(p in self.peers.bound for p in ("clustering", "actor_critic")) and \
            self.obs_pub.get_subscription_count() > 0 and \
            self.reward_pub.get_subscription_count() > 0

    def _waiting_for(self) -> str:
        missing = [p for p in ("clustering", "actor_critic") if p not in self.peers.bound]
        if missing:
            why = "; ".join(self.elsewhere[m] for m in missing if m in self.elsewhere)
            return (f"waiting for {' and '.join(missing)} of run {self.run_id}"
                    f" ({', '.join(m + '_info' for m in missing)}){': ' + why if why else ''}")
        return "waiting for subscribers of observation and reward"

    def _check_startup(self) -> None:
        if self.draining or self.finished:
            return  # shutting down: the learners leaving is no start-up problem
        if not self._startup_warned and time.monotonic() - self._t_start > \
                self.settings.startup_timeout:
            self._startup_warned = True
            self.get_logger().warning(f"{self._waiting_for()} for {self.settings.startup_timeout:g} s"
                                      " (are they running, in this namespace and run?)")

    # -- gym env -------------------------------------------------------------------------------
    def _watch_td(self) -> None:
        """Subscribe to ``td_error`` for the run's last episode (lock-step with max_episodes)."""
        if self.td_sub is None and self.lock_step and self.settings.max_episodes > 0 and \
                self.episodes_done >= self.settings.max_episodes - 1:
            self.td_sub = self.subscribe_loop(self._F64, "td_error", "actor_critic", self._on_td)
            self._td_matched = False

    def _reset(self) -> list[float]:
        if self._resumed or self.started:
            obs, _ = self.env.reset()
        else:
            obs, _ = self.env.reset(seed=self.env_cfg.seed)
        self.started = True
        return np.asarray(obs, dtype=np.float64).ravel().tolist()

    def _begin_episode(self) -> None:
        self._watch_td()
        x = self._reset()
        self.step_t, self.ep_return, self.prev_ended = 0, 0.0, False
        self._publish_step(x, 0.0, False, False)

    def _publish_step(self, x: list[float], reward: float, term: bool, trunc: bool) -> None:
        key = (self.episode, self.step_t)
        om = self._c_obs.encode(P.encode_observation(self.run_id, key, term, trunc, x))
        rm = self._c_rew.encode(P.encode_reward(self.run_id, key, reward, term, trunc))
        self.send(self.obs_pub, om)  # the observation first: it starts the step's critical path
        self.send(self.reward_pub, rm)
        self.counters.steps += 1
        self.last_sent = (om, rm)
        if term or trunc:
            self.last_final = (om, rm)
            self.awaiting = None
        else:
            self.awaiting = key
            self.awaiting_since = time.monotonic()
            self.deadline = self.awaiting_since + self.settings.action_timeout
            self._loop_runs()

    def _limit_reached(self) -> bool:
        m = self.settings.max_episodes
        return m > 0 and self.episodes_done >= m

    def _env_step(self, actions: list[int]) -> None:
        obs, r, term, trunc, _ = self.env.step(to_env_action(self.env.action_space, np.asarray(actions)))
        self.step_t += 1
        self.ep_return += float(r)
        x = np.asarray(obs, dtype=np.float64).ravel().tolist()
        reward = float(r)
        if term and self.env_cfg.replace_terminal_reward:
            reward = self.env_cfg.terminal_reward
        term, trunc = end_flags(self.env_cfg, bool(term), bool(trunc))
        self._publish_step(x, reward, bool(term), bool(trunc))
        if term or trunc:
            self._end_episode(bool(term), bool(trunc))

    def _end_episode(self, term: bool, trunc: bool) -> None:
        msg = floats(self._lay_ep, P.encode_episode(self.run_id, self.episode, self.step_t,
                                                    self.ep_return, term, trunc))
        if self.lock_step:  # published once its last step has been learned (see _learned)
            self.unlearned[self.episode] = (self.step_t, msg)
            self.deadline = time.monotonic() + self.settings.action_timeout
        else:
            self.episode_pub.publish(msg)
        self.lengths.append(self.step_t)
        self.counters.episodes += 1
        self.episodes_done += 1
        self.prev_ended = True
        if self.env is not None:
            self._env_rng = self.env.unwrapped.np_random.bit_generator.state
        self.episode += 1
        self._boundary_episode = self.episode
        self.maybe_periodic_save(self.episodes_done)
        if self._limit_reached():
            self.get_logger().info(f"{self.episodes_done} episodes done (max_episodes); idle")

    def _tick(self) -> None:
        if not self.active:
            return  # deactivated: no step until activate
        if self._limit_reached():
            if self.unlearned and self.lock_step:
                if self.td_sub is not None and not self._td_matched and \
                        self.td_sub.get_publisher_count() > 0:
                    self._td_matched = True  # matched after the TD error went out: ask again now
                    self._resend(quiet=True)
                elif time.monotonic() > self.deadline:
                    self._resend()  # the final step's TD error did not come: ask again
            return
        if not self.started:
            if self._ready():
                self._begin_episode()
            else:
                self._check_startup()
            return
        if self.lock_step:
            if self.prev_ended:
                self._begin_episode()
            elif self.awaiting is not None and time.monotonic() > self.deadline:
                self._resend()
            return
        # free-running: one step per tick on the latest action
        if self.prev_ended:
            self._begin_episode()
            return
        key = (self.episode, self.step_t)
        if self.latest_action is None or self.latest_action[0] != key:
            self.counters.late += 1
        acts = self.latest_action[1] if self.latest_action is not None else [0] * len(self.n_actions)
        self._env_step(acts)

    def _learned(self, key: P.Key) -> None:
        """Lock-step: the TD error (or the action) of step ``key`` exists, so every episode that
        ended before it has been learned to its end: publish their ``episode`` messages."""
        for e in sorted(self.unlearned):
            n, msg = self.unlearned[e]
            if e < key[0] or (e == key[0] and key[1] >= n):
                self.episode_pub.publish(msg)
                del self.unlearned[e]

    def _on_td(self, raw: Any) -> None:
        if not self.unlearned:
            return
        key, _ = P.decode_td(self._c_td.decode(raw), self.run_id)
        self._learned(key)
        if not self.unlearned:
            self._loop_runs()

    def _resend(self, quiet: bool = False) -> None:
        assert self.last_sent is not None
        om, rm = self.last_sent
        if self.unlearned and self.last_final is not None and self.last_final is not self.last_sent:
            # the ended episode's final step may be what a restarted learner misses (its reward
            # went to the process that was killed): send it again first
            self.obs_pub.publish(self.last_final[0])
            self.reward_pub.publish(self.last_final[1])
        self.obs_pub.publish(om)
        self.reward_pub.publish(rm)
        self.counters.resent += 1
        self.deadline = time.monotonic() + self.settings.action_timeout
        if quiet:
            return
        self.resends += 1
        what = self._waited()
        self.warn(f"no {what} within {self.settings.action_timeout} s; sending the"
                  " observation again (are clustering and actor_critic running?)", period=5.0,
                  kind="resend")
        if self.resends >= STALL_RESENDS and not self.stalled_said:
            self.stalled_said = True
            self.get_logger().error(self._stall_text())

    def _waited(self) -> str:
        return f"action for step {self.awaiting}" if self.awaiting is not None else \
            f"TD error for the last step of episode {max(self.unlearned)}"

    def _stall_text(self) -> str:
        return (f"the loop is stalled: no {self._waited()} after {self.resends} re-sends"
                f" ({time.monotonic() - self.awaiting_since:.0f} s); see the learners' logs"
                " (a learner refusing every copy, or not running)")

    def _loop_runs(self) -> None:
        """Lock-step: the step waited for was answered: the stall (if one was said) is over."""
        if self.stalled_said:
            self.get_logger().info(f"the loop runs again (it was stalled for {self.resends}"
                                   " re-sends)")
        self.resends, self.stalled_said = 0, False

    def _on_action(self, msg: Any) -> None:
        key, acts = P.decode_action(self._c_act.decode(msg), self.n_actions, self.run_id)
        if self.robot is not None:
            self.robot.act(key, acts)
            return
        if not self.lock_step:
            if self.latest_action is not None and key <= self.latest_action[0]:
                self.counters.stale += 1
                return
            self.latest_action = (key, acts)
            return
        if key != self.awaiting:
            if self.awaiting is not None and key > self.awaiting:
                self.reject(f"action for step {key} while waiting for {self.awaiting}", "action")
            else:
                self.counters.duplicate += 1
            return
        self._learned(key)
        self._env_step(acts)
        if self.prev_ended and not self._limit_reached():
            self._begin_episode()  # the next episode's first observation, as the runner's autoreset

    def status(self) -> tuple[int, str, dict[str, Any]]:
        self._reannounce()
        level = 0
        msg = f"run {self.run_id}, episode {self.episode}, step {self.step_t}"
        if self.lock_step and self.awaiting is not None and \
                time.monotonic() - self.awaiting_since > self.settings.action_timeout:
            level, msg = 1, f"waiting for the action of step {self.awaiting}"
        if self.lock_step and self.stalled_said:
            level, msg = 2, self._stall_text()
        if not self.started:
            level, msg = 1, self._waiting_for() if not self._ready() else \
                "waiting for the first sensor message" if self.robot is not None else \
                "starting the first episode"
        if self._waiting_for_clock():
            level, msg = 1, "waiting for /clock (use_sim_time is true): no step until it comes"
            if time.monotonic() - self._t_start > 2.0:
                self.warn("use_sim_time is true and no /clock has come: the node's clock stands"
                          " still, so nothing steps (is the simulator publishing /clock?)",
                          period=30.0, kind="no clock")
        extra: dict[str, Any] = {"run": self.run_id, "episode": self.episode,
                                 "mean_length_last_100": round(float(np.mean(self.lengths[-100:])), 2)
                                 if self.lengths else 0.0}
        if self.robot is not None:
            level, msg = self.robot.status(level, msg, extra)
        return level, msg, extra

    def _waiting_for_clock(self) -> bool:
        """Free-running with ``use_sim_time`` and no ``/clock`` yet: the node's clock stands at
        zero and its timers never fire (lock-step steps on the steady clock)."""
        return not self.lock_step and bool(self.get_parameter("use_sim_time").value) and \
            self.get_clock().now().nanoseconds == 0

    def executor_held(self, seconds: float) -> None:
        """The executor (and with it the watchdog's timer) has run nothing for ``seconds``: the
        watchdog's rule is applied from the stall watch's thread.  No lock: the main thread may
        meanwhile finish its callback and send a learned command, and either order is safe (a
        neutral after a fresh command stops the robot until the next one; a fresh command after
        the neutral is a live learner's), a DDS writer takes concurrent writes, and
        ``last_command`` is replaced as a whole."""
        robot = self.robot
        if self.configured and self.active and robot is not None and not self.draining:
            robot.stop_if_stale(f"watchdog, executor held {seconds:.1f} s")

    def begin_drain(self) -> None:
        super().begin_drain()
        if self.configured and self.robot is not None:  # the robot stops first: no command after
            self.robot.neutral("shutdown", confirm=True)

    def finish(self) -> None:
        if self.configured and self.robot is not None and not self.draining:
            self.robot.neutral("shutdown", confirm=True)
        super().finish()

    def activated(self) -> None:
        """Active again: the step waited for gets its full time-out (lock-step re-sends it)."""
        self.deadline = time.monotonic() + self.settings.action_timeout
        self.awaiting_since, self.resends = time.monotonic(), 0

    def deactivated(self) -> None:
        """Inactive: no step, and a robot gets the neutral command, acknowledged."""
        if self.robot is not None:
            self.robot.neutral("deactivate", confirm=True)

    # -- checkpoint: the env's RNG at the last episode boundary ---------------------------------
    def _save(self, path: Path) -> Path | None:
        if self.env is None:
            return None
        if self._env_rng is None:
            return None  # no episode has ended yet: nothing to resume from
        meta = {"kind": "env_bridge", "env_id": self.env_cfg.env_id, "run": self.run_id,
                "episode": self._boundary_episode, "env_rng": self._env_rng}
        return save_arrays(path, {"lengths": np.asarray(self.lengths, dtype=np.int64)}, meta)

    def _restore(self) -> None:
        path = self.settings.checkpoint_path
        if not path or not checkpoint_exists(path) or self.env is None:
            return
        try:
            _, meta, used = load_with_fallback(path)
        except CheckpointError as exc:
            raise ValueError(f"env_bridge: {exc}") from None
        if meta.get("kind") != "env_bridge" or meta.get("env_id") != self.env_cfg.env_id:
            raise ValueError(f"env_bridge: {used} is not an env_bridge checkpoint of"
                             f" {self.env_cfg.env_id}")
        try:
            rng = np.random.Generator(np.random.PCG64())
            rng.bit_generator.state = meta["env_rng"]
            episode = int(meta["episode"])
            saved_run = int(meta.get("run") or 0)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"env_bridge: {used}: its metadata is not valid ({exc})") from None
        if not 0 <= episode < P.KEY_LIMIT or not 0 <= saved_run < P.RUN_ID_LIMIT:
            raise ValueError(f"env_bridge: {used}: its episode or run id is out of range")
        self.env.unwrapped.np_random = rng
        self._env_rng = meta["env_rng"]
        self.episode = self._boundary_episode = episode
        if saved_run and self.run_id and saved_run != self.run_id:
            self.get_logger().warning(f"{used} is of run {saved_run}; run_id says {self.run_id}:"
                                      f" going on as run {self.run_id}")
        self.run_id = self.run_id or saved_run
        self._resumed = True
        self.get_logger().info(f"restored the env's RNG from {used}; next episode {self.episode}")


def main(args: list[str] | None = None) -> int:
    return run(EnvBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
