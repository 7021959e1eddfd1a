"""``actor_critic``: the actor-critic layer (eqs. 7-12) on the clustering layer's spikes.

Subscribes to ``spikes`` and ``reward`` (and the latched ``env_info`` and ``clustering_info``);
joins them by ``(episode, step)``, computes the TD error of the transition into that step and the
next action, and publishes ``td_error`` (broadcast: the clustering node modulates with it),
``action`` (none for an episode's final step) and, once it is ready, the latched
``actor_critic_info``.

Lock-step: steps are taken strictly in order; a repeated spike is answered by repeating the TD
error and action of that step (the recovery from a lost message).  Free-running: the newest
complete step is taken; skipped steps are counted ``dropped``.  Only messages of the node's run
are used; a reward above ``reward_limit`` is refused, and a step that would make the weights
non-finite is refused with the state kept.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..core.actor_critic import ActorCriticConfig
from ..core.checkpoint import (
    CheckpointError,
    actor_critic_state,
    load_with_fallback,
    restore_actor_critic,
    save_arrays,
)
from ..core.checkpoint import exists as checkpoint_exists
from ..core.params import ParamError
from ..core.stages import StateError
from . import protocol as P
from .common import LATCHED_QOS, LOOP_QOS, Codec, LearnerNode, info_msg, run
from .settings import ActorCriticNodeSettings

MAX_BUFFER = P.MAX_BUFFER
MAX_EPISODE_JUMP = P.MAX_EPISODE_JUMP


class ActorCriticNode(LearnerNode):
    NODE = "actor_critic"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE, **kwargs)
        from std_msgs.msg import Float64MultiArray, Int64MultiArray, String

        self.cfg: ActorCriticConfig = self.declare_config("cfg", ActorCriticConfig)
        self.settings: ActorCriticNodeSettings = self.declare_config("settings",
                                                                     ActorCriticNodeSettings)
        self.start_params()
        self.lock_step = self.settings.timing == "lock_step"
        self.run_id: int | None = self.settings.run_id or None
        self.stage: Any = None
        self.n_actions: list[int] | None = None
        self.n_hidden: int | None = None
        self.seq = P.Sequencer()
        self.spikes: dict[P.Key, int] = {}
        self.rewards: dict[P.Key, P.Reward] = {}
        self.pending_end: P.Reward | None = None  # free-running: the newest episode end not learned
        self.last_out: list[Any] = []
        self.returns: list[float] = []
        self._diverged_warned = False
        self.counters.declare("ends_not_learned", "restarts", "early", "state_refused")
        self.td_pub = self.create_publisher(Float64MultiArray, "td_error", LOOP_QOS)
        self.action_pub = self.create_publisher(Int64MultiArray, "action", LOOP_QOS)
        self.info_pub = self.create_publisher(String, "actor_critic_info", LATCHED_QOS)
        self.create_subscription(Float64MultiArray, "reward", self._on_reward, LOOP_QOS, raw=True)
        self.create_subscription(Int64MultiArray, "spikes", self._on_spike, LOOP_QOS, raw=True)
        self._c_reward = Codec(Float64MultiArray, P.REWARD, 6)
        self._c_spike = Codec(Int64MultiArray, P.SPIKES, 4)
        self._c_td = Codec(Float64MultiArray, P.TD_ERROR, 4)
        self._c_act: Codec | None = None
        self._Int64MultiArray = Int64MultiArray
        self._info_subs = [
            self.create_subscription(String, "env_info", self._on_env_info, LATCHED_QOS),
            self.create_subscription(String, "clustering_info", self._on_clustering_info, LATCHED_QOS)]
        self.start_common(self.settings)

    # -- set-up --------------------------------------------------------------------------------
    def _on_env_info(self, msg: Any) -> None:
        if self.stage is not None:
            return
        info = P.decode_env_info(msg.data)
        if self.run_id is not None and info.run != self.run_id:
            raise P.ForeignRun(f"env_info of run {info.run}; this node follows run {self.run_id}")
        self.run_id = info.run
        self.n_actions = info.n_actions
        self._build()

    def _on_clustering_info(self, msg: Any) -> None:
        if self.stage is not None:
            return
        run, hidden = P.decode_stage_info(msg.data, "clustering_info")
        if self.run_id is not None and run != self.run_id:
            raise P.ForeignRun(f"clustering_info of run {run}; this node follows run {self.run_id}")
        self.run_id = run
        self.n_hidden = hidden
        self._build()

    def _build(self) -> None:
        if self.stage is not None or self.n_actions is None or self.n_hidden is None:
            return
        from ..core.agent import ActorCriticStage

        try:
            stage = ActorCriticStage(self.cfg, self.n_hidden, self.n_actions, 1)
            stage.warm_up()
        except (ParamError, ValueError) as exc:
            self._fatal(f"cannot build the actor-critic: {exc}")
            return
        path = self.settings.checkpoint_path
        if path and checkpoint_exists(path):
            try:
                arrays, meta, used = load_with_fallback(path)
                if meta.get("kind") not in (None, "actor_critic_node", "agent"):
                    raise CheckpointError(f"{used} is a checkpoint of {meta.get('kind')}, not of"
                                          " actor_critic")
                restore_actor_critic(stage, arrays, meta)
            except CheckpointError as exc:
                self._fatal(f"{exc}; refusing to start (move the file away or fix the preset)")
                return
            self.get_logger().info(f"restored {used} (episode {int(stage.episode[0])})")
        stage.guard = True
        stage.learning = self.settings.learning
        self.stage = stage
        for sub in self._info_subs:  # read once: keep the executor's wait set small
            self.destroy_subscription(sub)
        k = len(self.n_actions)
        self._c_act = Codec(self._Int64MultiArray, P.ACTION.format(k), 3 + k)
        self.info_pub.publish(info_msg(json.dumps({"run": self.run_id, "n_hidden": self.n_hidden,
                                                   "n_actions": self.n_actions})))
        self.get_logger().info(f"run {self.run_id}: {self.n_hidden} hidden states, actions"
                               f" {self.n_actions}, {self.settings.timing}")
        self._process()

    def _fatal(self, text: str) -> None:
        self.get_logger().fatal(text)
        self.exit_code = 2
        self.finished = True

    # -- the loop ------------------------------------------------------------------------------
    def _on_spike(self, msg: Any) -> None:
        if self.stage is None:
            self.counters.add("early")
            return
        key, w = P.decode_spike(self._c_spike.decode(msg), self.n_hidden, self.run_id)
        self._follow_restart(key)
        kind = self.seq.classify(key)
        if kind == "last":
            self.counters.duplicate += 1
            for pub, m in self.last_out:  # our answer was lost: send it again
                pub.publish(m)
            self.counters.resent += bool(self.last_out)
            return
        self.seq.check_ahead(key, self.lock_step, "spike")
        if key in self.spikes and self.lock_step and kind == "ahead":
            # The same later step again: clustering answers a re-sent observation, so the steps
            # between (lost with a node that stopped) will never come.  Go on from this one.
            self.counters.dropped += max(1, self.seq.skipped(key))
            self.get_logger().warning(f"steps {self.seq.expected} to {key} are missing (a node was"
                                      f" restarted?); going on from {key}")
            self.seq = P.Sequencer()
            self._process()
            return
        if kind == "old":
            self.counters.stale += 1
            return
        if key in self.spikes:
            self.counters.duplicate += 1
            return
        self.spikes[key] = w
        self._trim(self.spikes)
        self._process()

    def _on_reward(self, msg: Any) -> None:
        if self.stage is None:
            self.counters.add("early")
            return
        r = P.decode_reward(self._c_reward.decode(msg), self.run_id)
        if abs(r.reward) > self.settings.reward_limit:
            raise P.ProtocolError(f"reward {r.key}: {r.reward:.6g} is beyond reward_limit"
                                  f" {self.settings.reward_limit:g}")
        self._follow_restart(r.key)
        kind = self.seq.classify(r.key)
        if kind == "old":
            self.counters.stale += 1
            return
        if kind == "last" or r.key in self.rewards:
            self.counters.duplicate += 1
            return
        self.seq.check_ahead(r.key, self.lock_step, "reward")
        self.rewards[r.key] = r
        if r.ended:
            self.pending_end = r  # kept apart: the 64-entry buffer may trim it before its spike comes
        self._trim(self.rewards)
        self._process()

    def _follow_restart(self, key: P.Key) -> None:
        if self.seq.restarted(key):
            self.get_logger().warning(f"step {key} after {self.seq.last}: the environment of this"
                                      " run started again (env_bridge restarted?); following it")
            self.seq, self.spikes, self.rewards, self.pending_end = P.Sequencer(), {}, {}, None
            self.counters.add("restarts")

    def _trim(self, d: dict) -> None:
        while len(d) > MAX_BUFFER:  # never the step waited for: the farthest one
            d.pop(max(d))
            if self.lock_step:  # free-running: counted when a later step skips over it
                self.counters.dropped += 1

    def _process(self) -> None:
        while self.stage is not None:
            common = self.spikes.keys() & self.rewards.keys()
            if not common:
                return
            if self.lock_step:
                key = self.seq.expected if self.seq.last is not None else min(common)
                if key not in common:
                    return
            else:
                key = self._skipped_end(max(common))
                self.counters.dropped += self.seq.skipped(key)
            for d in (self.spikes, self.rewards):
                for k in [k for k in d if k < key]:
                    del d[k]
            self._step(key, self.spikes.pop(key), self.rewards.pop(key))

    def _skipped_end(self, key: P.Key) -> P.Key:
        """Free-running, before step ``key``: the episode ends among the skipped steps.  The end of
        the episode of the last step taken, if its reward came, is learned first (on the newest
        spike before it; its own was dropped): returns its key.  Ends of episodes that were not
        seen at all are closed without learning.  Otherwise the next episode's first step would
        bootstrap across the boundary and the episode count (epsilon) would fall behind."""
        last, end = self.seq.last, self.pending_end
        n = min(self.seq.episodes_skipped(key), MAX_EPISODE_JUMP)
        if n == 1 and end is not None and end.key[0] == last[0]:
            older = [k for k in self.spikes if k < end.key]
            self.spikes[end.key] = self.spikes[max(older)] if older else int(self.stage.state.prev_j[0])
            self.rewards[end.key] = end
            return end.key
        if n > 0:
            self.stage.close_episodes(n)
            self.counters.episodes += n
            self.counters.add("ends_not_learned", n)
        return key

    def _step(self, key: P.Key, winner: int, r: P.Reward) -> None:
        p = self.take_pending()
        if "cfg" in p:
            self.stage.reconfigure(self.cfg)
        if "settings" in p:
            self.stage.learning = self.settings.learning
        try:
            delta, action = self.stage.step(np.asarray([winner]), np.asarray([r.reward]),
                                            np.asarray([r.terminated]), np.asarray([r.truncated]))
        except StateError as exc:
            self.counters.add("state_refused")
            self.warn(f"step {key}: {exc}")
            return
        e, t = key
        # the action first: the env step it triggers and the TD modulation run in parallel
        out = [] if r.ended else [(self.action_pub, self._c_act.encode(
            [self.run_id, e, t, *action[0].tolist()]))]
        out.append((self.td_pub, self._c_td.encode([float(self.run_id), float(e), float(t),
                                                    float(delta[0])])))
        for pub, m in out:
            self.send(pub, m)
        self.last_out = out
        self.counters.steps += 1
        self.seq.advance(key, r.ended)
        if r.ended:
            self.pending_end = None
            self.counters.episodes += 1
            self.maybe_periodic_save(self.counters.episodes)

    def status(self) -> tuple[int, str, dict[str, Any]]:
        if self.stage is None:
            return 1, "waiting for env_info and clustering_info", {"run": self.run_id or 0}
        s = self.stage.state
        top = max(float(np.abs(s.w_v).max(initial=0.0)), float(np.abs(s.w_a).max(initial=0.0)))
        level, text = 0, f"run {self.run_id}, step {self.seq.last}"
        if not self.stage.learning:
            text += " (learning off)"
        if top > self.settings.value_limit:
            level, text = 1, (f"the learner diverges: max |weight| = {top:.3g} > value_limit"
                              f" {self.settings.value_limit:g} (lower critic_lr, actor_lr or gamma)")
            if not self._diverged_warned:
                self.get_logger().warning(text)
                self._diverged_warned = True
        return level, text, {"run": self.run_id, "epsilon": float(self.stage.eps[0]),
                             "schedule_episode": int(self.stage.episode[0]),
                             "learning": self.stage.learning, "max_abs_weight": top}

    # -- checkpoint ----------------------------------------------------------------------------
    def _save(self, path: Path) -> Path | None:
        if self.stage is None:
            return None
        arrays, meta = actor_critic_state(self.stage)
        return save_arrays(path, arrays, {**meta, "kind": "actor_critic_node", "run": self.run_id,
                                          "last_step": list(self.seq.last or ())})


def main(args: list[str] | None = None) -> int:
    return run(ActorCriticNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
