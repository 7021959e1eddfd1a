"""``actor_critic``: the actor-critic layer (eqs. 7-12) on the clustering layer's spikes.

Subscribes to ``spikes`` and ``reward`` (and the latched ``env_info`` and ``clustering_info``);
joins them by ``(episode, step)``, computes the TD error of the transition into that step and the
next action, and publishes ``td_error`` (broadcast: the clustering node modulates with it),
``action`` (none for an episode's final step) and, once it is ready, the latched
``actor_critic_info``.

Lock-step: steps are taken strictly in order; a repeated spike is answered by repeating the TD
error and action of that step (the recovery from a lost message).  Free-running: the newest
complete step is taken; skipped steps are counted ``dropped``.  Rewards come only from the bound
env_bridge process and spikes only from the bound clustering (:mod:`feast_rl_ros.nodes.peers`).
A step whose reward is beyond ``reward_limit`` (as it is when the step is taken), that would make
the weights non-finite, or that clustering answered with a :data:`~.protocol.SKIP` spike is
*skipped*: answered with the last action and a TD error of 0, nothing learned (counted
``skipped``), so the loop goes on.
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
from ..settings.nodes import ActorCriticNodeSettings
from . import protocol as P
from .common import LATCHED_QOS, LOOP_QOS, Codec, LearnerNode, run
from .peers import Peer

MAX_BUFFER = P.MAX_BUFFER
MAX_SCHEDULE_JUMP = 100_000
"""Episodes a resynchronisation advances epsilon's schedule by at most."""


class ActorCriticNode(LearnerNode):
    NODE = "actor_critic"
    ROLE = "actor_critic"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE, **kwargs)

        self.cfg: ActorCriticConfig = self.declare_config("cfg", ActorCriticConfig)
        self.settings: ActorCriticNodeSettings = self.declare_config("settings",
                                                                     ActorCriticNodeSettings)
        self.start_params()
        self.start_lifecycle()

    def configure(self) -> None:
        """The *configure* transition: publishers, subscriptions, timers, the checkpoint."""
        from std_msgs.msg import Float64MultiArray, Int64MultiArray, String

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
        self.last_action: list[int] | None = None  # of the last step answered (a skip repeats it)
        self.last_winner: int | None = None  # the spike and reward of seq.last (conflicts)
        self.last_reward: P.Reward | None = None
        self.returns: list[float] = []
        self._diverged_warned = False
        self._infos: dict[str, tuple[str, bytes]] = {}  # set-up messages until both have come
        self.counters.declare("ends_not_learned", "restarts", "early", "state_refused", "skipped")
        self.td_pub = self.create_publisher(Float64MultiArray, "td_error", LOOP_QOS)
        self.action_pub = self.create_publisher(Int64MultiArray, "action", LOOP_QOS)
        self.info_pub = self.create_publisher(String, "actor_critic_info", LATCHED_QOS)
        self.subscribe_loop(Float64MultiArray, "reward", "env_bridge", self._on_reward)
        self.subscribe_loop(Int64MultiArray, "spikes", "clustering", self._on_spike)
        self._c_reward = Codec(Float64MultiArray, P.REWARD, 6)
        self._c_spike = Codec(Int64MultiArray, P.SPIKES, 4)
        self._c_td = Codec(Float64MultiArray, P.TD_ERROR, 4)
        self._c_act: Codec | None = None
        self._Int64MultiArray = Int64MultiArray
        self.subscribe_info("env_bridge", self._on_env_info)  # kept: restarted peers
        self.subscribe_info("clustering", self._on_clustering_info)
        self.start_common(self.settings)

    # -- set-up --------------------------------------------------------------------------------
    def _on_env_info(self, text: str, instance: bytes) -> None:
        info = P.decode_env_info(text)
        if self.run_id is not None and info.run != self.run_id:
            raise P.ForeignRun(f"env_info of run {info.run}; this node follows run {self.run_id}")
        if self.stage is not None:
            if info.n_actions != self.n_actions:
                self.refuse_rival("env_bridge", instance, "env_info")
                raise P.ProtocolError(f"env_info with actions {info.n_actions}; this actor-critic"
                                      f" has {self.n_actions}: restart it to follow", "another env")
            self.offer_peer("env_bridge", instance, json.loads(text))
            return
        self.run_id = info.run
        self.n_actions = info.n_actions
        self._infos["env_bridge"] = (text, instance)
        self._build()

    def _on_clustering_info(self, text: str, instance: bytes) -> None:
        run, hidden = P.decode_stage_info(text, "clustering_info")
        if self.run_id is not None and run != self.run_id:
            raise P.ForeignRun(f"clustering_info of run {run}; this node follows run {self.run_id}")
        if self.stage is not None:
            if hidden != self.n_hidden:
                self.refuse_rival("clustering", instance, "clustering_info")
                raise P.ProtocolError(f"clustering_info with {hidden} hidden neurons; this"
                                      f" actor-critic has {self.n_hidden}: restart it to follow",
                                      "another layer")
            self.offer_peer("clustering", instance, json.loads(text))
            return
        self.run_id = run
        self.n_hidden = hidden
        self._infos["clustering"] = (text, instance)
        self._build()

    def peer_switched(self, role: str, old: Peer | None, new: Peer) -> None:
        """A restarted env_bridge starts its stream again: what was held belonged to the old
        one; a restarted clustering's spikes start again too."""
        if role == "env_bridge":
            self.seq, self.spikes, self.rewards, self.pending_end = P.Sequencer(), {}, {}, None
            self.counters.add("restarts")
            self.announce_again()  # the new bridge takes this node as its peer once it says so
        elif role == "clustering":
            self.spikes = {}

    def _build(self) -> None:
        if self.stage is not None or self.n_actions is None or self.n_hidden is None:
            return
        from ..core.agent import ActorCriticStage

        try:
            with self.setting_up("building the actor-critic"):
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
        for role, (text, instance) in self._infos.items():
            self.offer_peer(role, instance, json.loads(text))
        self._infos = {}
        k = len(self.n_actions)
        self._c_act = Codec(self._Int64MultiArray, P.ACTION.format(k), 3 + k)
        self.announce(self.info_pub, {"run": self.run_id, "n_hidden": self.n_hidden,
                                      "n_actions": self.n_actions})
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
        kind = self.seq.classify(key)
        if kind == "last":
            self.counters.duplicate += 1
            self._conflict("spike", key, self.last_winner, w)
            for pub, m in self.last_out:  # our answer was lost: send it again
                pub.publish(m)
            self.counters.resent += bool(self.last_out)
            return
        if kind == "old":
            self.counters.stale += 1
            return
        if self.lock_step and (self.seq.far_ahead(key) or (key in self.spikes and kind == "ahead")):
            # The same later step again (clustering answers a re-sent observation), or one far
            # ahead: the steps between will never come (answered by a process that is gone).
            self._resync(key, f"spike {key} while this node waits for {self.seq.expected}")
            self.spikes[key] = w
            self._process()
            return
        if key in self.spikes:
            self.counters.duplicate += 1
            self._conflict("spike", key, self.spikes[key], w)
            return
        self.spikes[key] = w
        self._trim(self.spikes)
        self._process()

    def _on_reward(self, msg: Any) -> None:
        if self.stage is None:
            self.counters.add("early")
            return
        r = P.decode_reward(self._c_reward.decode(msg), self.run_id)
        kind = self.seq.classify(r.key)
        if kind == "old":
            self.counters.stale += 1
            return
        if kind == "last" or r.key in self.rewards:
            self.counters.duplicate += 1
            kept = self.last_reward if kind == "last" else self.rewards[r.key]
            self._conflict("reward", r.key, kept, r)
            return
        if self.lock_step and self.seq.far_ahead(r.key):
            self._resync(r.key, f"reward {r.key} is far ahead of {self.seq.expected}")
        self.rewards[r.key] = r
        if r.ended:
            self.pending_end = r  # kept apart: the 64-entry buffer may trim it before its spike comes
        self._trim(self.rewards)
        self._process()

    def _conflict(self, what: str, key: P.Key, kept: Any, got: Any) -> None:
        """One step sent twice with different content (a re-send is the same bytes): counted
        ``conflicts`` and said; the first one stays."""
        if kept is not None and kept != got:
            self.counters.conflicts += 1
            self.warn(f"{what} {key} came again with another content; the first is kept",
                      kind=f"{what}:conflict")

    def _resync(self, key: P.Key, why: str) -> None:
        """Follow the bridge from ``key``: the steps between are given up, the episodes that
        ended meanwhile are closed (epsilon's schedule counts them)."""
        self.counters.resyncs += 1
        self.counters.dropped += max(1, self.seq.skipped(key))
        self.warn(f"lost track of the run ({why}); going on from {key}", kind="resync")
        n = min(self.seq.episodes_skipped(key), MAX_SCHEDULE_JUMP)
        if n > 0:
            self.stage.close_episodes(n)
            self.counters.episodes += n
            self.counters.add("ends_not_learned", n)
        self.seq.resync()
        self.spikes = {k: v for k, v in self.spikes.items() if k >= key}
        self.rewards = {k: v for k, v in self.rewards.items() if k >= key}

    def _trim(self, d: dict) -> None:
        """At most :data:`MAX_BUFFER` held: lock-step drops the farthest step (never the one waited
        for), free-running the oldest (only the newest steps matter: after a pause, the newest
        rewards must not be the ones dropped, or no spike would ever find its reward again)."""
        while len(d) > MAX_BUFFER:
            if self.lock_step:
                d.pop(max(d))
                self.counters.dropped += 1
            else:  # counted when a later step skips over it
                d.pop(min(d))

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
        n = min(self.seq.episodes_skipped(key), MAX_SCHEDULE_JUMP)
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

    def settings_changed(self, attrs: set[str]) -> None:
        if self.stage is None:
            return
        if "cfg" in attrs:
            self.stage.reconfigure(self.cfg)
        if "settings" in attrs:
            self.stage.learning = self.settings.learning

    def _step(self, key: P.Key, winner: int, r: P.Reward) -> None:
        if winner == P.SKIP:
            self._skip(key, r, "clustering refused its observation")
            return
        if abs(r.reward) > self.settings.reward_limit:
            self.counters.rejected += 1
            self._skip(key, r, f"reward {r.reward:.6g} is beyond reward_limit"
                               f" {self.settings.reward_limit:g}")
            return
        try:
            delta, action = self.stage.step(np.asarray([winner]), np.asarray([r.reward]),
                                            np.asarray([r.terminated]), np.asarray([r.truncated]))
        except StateError as exc:
            self.counters.add("state_refused")
            self._skip(key, r, str(exc))
            return
        self._answer(key, r, float(delta[0]), action[0].tolist())
        self.last_winner = winner
        if r.ended:
            self.counters.episodes += 1
            self.maybe_periodic_save(self.counters.episodes)

    def _skip(self, key: P.Key, r: P.Reward, why: str) -> None:
        """Answer step ``key`` without learning from it (the last action again, a TD error of 0),
        so the loop goes on; an episode end is closed without being learned."""
        self.counters.add("skipped")
        self.warn(f"step {key} skipped, nothing learned from it: {why}", kind=f"skip:{why[:20]}")
        if r.ended:
            self.stage.close_episodes(1)
            self.counters.episodes += 1
            self.counters.add("ends_not_learned")
        action = self.last_action or [0] * len(self.n_actions)
        self._answer(key, r, 0.0, action)
        self.last_winner = P.SKIP

    def _answer(self, key: P.Key, r: P.Reward, delta: float, action: list[int]) -> None:
        e, t = key
        # the action first: the env step it triggers and the TD modulation run in parallel
        out = [] if r.ended else [(self.action_pub, self._c_act.encode(
            [self.run_id, e, t, *action]))]
        out.append((self.td_pub, self._c_td.encode([float(self.run_id), float(e), float(t),
                                                    delta])))
        for pub, m in out:
            self.send(pub, m)
        self.last_out = out
        self.last_reward = r
        if not r.ended:
            self.last_action = action
        self.counters.steps += 1
        self.seq.advance(key, r.ended)
        if r.ended:
            self.pending_end = None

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
