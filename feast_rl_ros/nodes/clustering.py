"""``clustering``: the FEAST clustering layers (eqs. 1-6) and their TD modulation (eqs. 13-14).

Subscribes to ``observation`` and ``td_error`` (and the latched ``env_info``); publishes
``spikes`` (the winner of the last layer), ``first_layer_spikes`` (every group's winner of the
first layer, with two layers only), the latched ``clustering_info`` (its run and hidden-layer
size: it is ready), the layer state on ``clustering_state`` and neuron markers on ``markers`` at
``state_period``.

Lock-step: observation ``(e, t+1)`` (or ``(e+1, 0)``) is held until the TD error of ``(e, t)`` has
been applied, the order of :meth:`feast_rl_ros.core.agent.Agent.step`.  A repeated observation is
answered by repeating its spike (the pipeline's recovery from a lost message); a step whose
observation would make the layers non-finite is answered with a :data:`~.protocol.SKIP` spike
(nothing learned, the loop goes on).  Free-running: each new observation is clustered at once; a
TD error is applied when it arrives (counted ``late`` if a newer observation came first).
Observations are taken only from the bound env_bridge process and TD errors only from the bound
actor_critic (see :mod:`feast_rl_ros.nodes.peers`); the bridge is the one source of truth for
the run's step, so a node that lost track of it follows it again (``resyncs``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.checkpoint import (
    CheckpointError,
    clustering_state,
    load_with_fallback,
    restore_clustering,
    save_arrays,
)
from ..core.checkpoint import exists as checkpoint_exists
from ..core.clustering import ClusteringConfig
from ..core.params import ParamError
from ..core.stages import StateError
from ..settings.nodes import ClusteringNodeSettings
from . import protocol as P
from .common import LOOP_QOS, Codec, LearnerNode, run
from .peers import Peer

MAX_BUFFER = P.MAX_BUFFER
MAX_AWAITING = 1024  # clustered steps awaiting their TD error (free-running: ~1 s at 1 kHz)
MAX_SCHEDULE_JUMP = 100_000
"""Episodes a resynchronisation advances the schedules by at most (the bridge's count is the
truth; beyond this many, the rest are not counted)."""
RANGE_SUMMARY_PERIOD = 60.0


class ClusteringNode(LearnerNode):
    NODE = "clustering"
    ROLE = "clustering"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE, **kwargs)

        self.cfg: ClusteringConfig = self.declare_config("cfg", ClusteringConfig)
        self.settings: ClusteringNodeSettings = self.declare_config("settings", ClusteringNodeSettings)
        self.start_params()
        self.start_lifecycle()

    def configure(self) -> None:
        """The *configure* transition: publishers, subscriptions, timers, the checkpoint."""
        from std_msgs.msg import Float64MultiArray, Int64MultiArray, String

        self.lock_step = self.settings.timing == "lock_step"
        self.run_id: int | None = self.settings.run_id or None
        self.stage: Any = None
        self.bounds: tuple[list[float], list[float]] | None = None
        self._range: tuple[Any, Any] | None = None  # observation values beyond: out of range
        self._range_report = (0.0, 0, "")  # (time of the last line, count then, first case since)
        self.seq = P.Sequencer()
        self.buffer: dict[P.Key, P.Observation] = {}
        self.awaiting_td: dict[P.Key, bool] = {}   # processed steps whose TD error is due -> ended
        self.last_td: P.Key | None = None
        # lock-step: the TD error waited for when the bridge re-sent held steps, and how often
        # each held step came again since (see _give_up_td)
        self._asked: tuple[P.Key | None, dict[P.Key, int]] = (None, {})
        self.last_spike: list[Any] = []
        self.counters.declare("out_of_range", "td_missed", "restarts", "early", "state_refused")
        self.last_data: tuple[float, ...] | None = None  # the observation of seq.last (conflicts)
        self._early_info: tuple[str, bytes] | None = None  # actor_critic_info before env_info
        self.spike_pub = self.create_publisher(Int64MultiArray, "spikes", LOOP_QOS)
        self.first_pub: Any = None  # created once the layers are known to be two
        from .common import LATCHED_QOS

        self.info_pub = self.create_publisher(String, "clustering_info", LATCHED_QOS)
        self._Float64MultiArray = Float64MultiArray
        self._Int64MultiArray = Int64MultiArray
        self.subscribe_loop(Float64MultiArray, "td_error", "actor_critic", self._on_td)
        self.subscribe_loop(Float64MultiArray, "observation", "env_bridge", self._on_obs)
        self._c_td = Codec(Float64MultiArray, P.TD_ERROR, 4)
        self._c_obs: Codec | None = None
        self._c_first: Codec | None = None
        self.subscribe_info("env_bridge", self._on_env_info)  # kept: a restarted bridge
        self.subscribe_info("actor_critic", self._on_actor_critic_info)
        self._c_spike = Codec(Int64MultiArray, P.SPIKES, 4)
        self.start_common(self.settings)
        from .visual import StatePublisher

        self.visual = StatePublisher(self) if self.settings.state_period > 0 else None

    # -- set-up once the env is known ----------------------------------------------------------
    def _effective(self, cfg: ClusteringConfig) -> ClusteringConfig:
        if cfg.obs_low or self.bounds is None:
            return cfg
        return dataclasses.replace(cfg, obs_low=list(self.bounds[0]), obs_high=list(self.bounds[1]))

    def _on_env_info(self, text: str, instance: bytes) -> None:
        info = P.decode_env_info(text)
        if self.run_id is not None and info.run != self.run_id:
            raise P.ForeignRun(f"env_info of run {info.run}; this node follows run {self.run_id}")
        if self.stage is not None:
            if info.obs_dim != self.stage.obs_dim:
                self.refuse_rival("env_bridge", instance, "env_info")
                raise P.ProtocolError(f"env_info of an environment with {info.obs_dim}-dimensional"
                                      f" observations; the layers take {self.stage.obs_dim}:"
                                      " restart clustering to follow it", "another environment")
            self.offer_peer("env_bridge", instance, json.loads(text))
            return
        if not self._build(info):
            return
        self.offer_peer("env_bridge", instance, json.loads(text))
        self.announce(self.info_pub, self._info)
        if self._early_info is not None:
            self._on_actor_critic_info(*self._early_info)
            self._early_info = None
        self._process()

    def _on_actor_critic_info(self, text: str, instance: bytes) -> None:
        run, _ = P.decode_stage_info(text, "actor_critic_info")
        if self.run_id is None:
            self._early_info = (text, instance)  # its run is judged once the env's is known
            return
        if run != self.run_id:
            raise P.ForeignRun(f"actor_critic_info of run {run}; this node follows run {self.run_id}")
        self.offer_peer("actor_critic", instance, json.loads(text))

    def peer_switched(self, role: str, old: Peer | None, new: Peer) -> None:
        """A restarted env_bridge: its stream starts again (at episode 0, or its checkpoint's);
        the steps held or awaiting a TD error belonged to the old one."""
        if role == "env_bridge":
            self.seq, self.buffer, self.awaiting_td, self.last_data = P.Sequencer(), {}, {}, None
            self.counters.add("restarts")
            self.announce_again()  # the new bridge takes this node as its peer once it says so

    def _build(self, info: P.EnvInfo) -> bool:
        """The layers for the env of ``info`` (and the checkpoint, if there is one)."""
        from ..core.agent import ClusteringStage

        dim = info.obs_dim
        if info.obs_low is not None:
            self.bounds = (info.obs_low, info.obs_high)
        cfg = self._effective(self.cfg)
        if not cfg.obs_low and self.bounds is None and info.env_id != "topics":
            self._fatal(f"{info.env_id} has unbounded observations: set 'obs_low' and"
                        " 'obs_high' in the clustering section")
            return False
        bad = [k for k in self.settings.marker_dims if k >= dim]
        if bad and self.settings.state_period > 0 and "marker_dims" in self._parameter_overrides:
            # given explicitly for dimensions that do not exist (the default draws what exists)
            self._fatal(f"'marker_dims' {self.settings.marker_dims}: the observation has {dim}"
                        f" dimensions, so {bad} do not exist")
            return False
        try:
            with self.setting_up("building the clustering layers"):
                stage = ClusteringStage(cfg, dim, 1)
                stage.warm_up()
        except (ParamError, ValueError) as exc:
            self._fatal(f"cannot build the clustering layers: {exc}")
            return False
        path = self.settings.checkpoint_path
        if path and checkpoint_exists(path):
            try:
                arrays, meta, used = load_with_fallback(path)
                if meta.get("kind") not in (None, "clustering_node", "agent"):
                    raise CheckpointError(f"{used} is a checkpoint of {meta.get('kind')}, not of"
                                          " clustering")
                restore_clustering(stage, arrays, meta)
            except CheckpointError as exc:
                self._fatal(f"{exc}; refusing to start (move the file away or fix the preset)")
                return False
            self.get_logger().info(f"restored {used} (episode {int(stage.episode[0])})")
        stage.guard = True
        stage.learning = self.settings.learning
        self.stage = stage
        self.run_id = info.run
        self._c_obs = Codec(self._Float64MultiArray, P.OBSERVATION.format(dim), 5 + dim)
        if len(stage.layers) > 1:
            g = stage.shapes[0][0]
            self._c_first = Codec(self._Int64MultiArray, P.FIRST_LAYER.format(g), 3 + g)
            self.first_pub = self.create_publisher(self._Int64MultiArray, "first_layer_spikes",
                                                   LOOP_QOS)
        self._info = {"run": self.run_id, "n_hidden": stage.n_hidden, "obs_dim": dim,
                      "layers": [list(s) for s in stage.shapes], "obs_low": list(cfg.obs_low),
                      "obs_high": list(cfg.obs_high)}
        from ..dims import describe

        self.get_logger().info(f"run {self.run_id}: {len(stage.layers)} layer(s)"
                               f" {[s[1] for s in stage.shapes]} over {dim}-dim observations,"
                               f" {self.settings.timing}; inputs: "
                               + "; ".join(describe(info.obs_names, cfg.obs_low, cfg.obs_high, dim)))
        return True

    def _fatal(self, text: str) -> None:
        self.get_logger().fatal(text)
        self.exit_code = 2
        self.finished = True

    # -- the loop ------------------------------------------------------------------------------
    def _on_obs(self, msg: Any) -> None:
        if self.stage is None:
            self.counters.add("early")  # before env_info: the bridge sends it again
            return
        data = self._c_obs.decode(msg)
        ob = P.decode_observation(data, self.stage.obs_dim, self.run_id)
        kind = self.seq.classify(ob.key)
        if kind == "last":
            self.counters.duplicate += 1
            self._conflict(ob, self.last_data, data)
            self._resend_spike()
            return
        if kind == "old":
            self.counters.stale += 1
            return
        if self.lock_step and self.seq.far_ahead(ob.key):
            self._resync(ob, f"observation {ob.key} is far ahead of {self.seq.expected}")
            return
        held = self.buffer.get(ob.key)
        if held is not None:
            self.counters.duplicate += 1
            self._conflict(ob, tuple(held.x), data)
            if self.lock_step and self.awaiting_td:
                waited = max(self.awaiting_td)
                if self._asked[0] != waited:
                    self._asked = (waited, {})
                copies = self._asked[1]
                copies[ob.key] = copies.get(ob.key, 0) + 1
                if copies[ob.key] >= 2:  # the same held step again, after we asked once
                    self._give_up_td()
                    return
            elif self.lock_step and ob.key != self.seq.expected:
                # the bridge sends a later step again: it is there, and the step we wait for
                # will not come (it was answered by a process that is gone)
                self._resync(ob, f"the bridge repeats {ob.key} while this node waits for"
                                 f" {self.seq.expected}")
                return
            self._resend_spike()  # our spike (or its TD error) was lost: send it again
            return
        if not self.lock_step:
            self.buffer.clear()  # only the newest observation matters
        self.buffer[ob.key] = ob
        if len(self.buffer) > MAX_BUFFER:  # never the step waited for: the farthest one
            self.buffer.pop(max(self.buffer))
            self.counters.dropped += 1
        self._process()

    def _conflict(self, ob: P.Observation, kept: tuple[float, ...] | None, data: Any) -> None:
        """One step sent twice with different observations (a re-send is the same bytes): counted
        ``conflicts`` and said; the first one stays."""
        if kept is not None and tuple(kept) != tuple(data[5:]):
            self.counters.conflicts += 1
            self.warn(f"observation {ob.key} came again with another content; the first is kept",
                      kind="observation:conflict")

    def _resync(self, ob: P.Observation, why: str) -> None:
        """Follow the bridge from ``ob`` (the one source of truth for the run's step): the steps
        held and those awaiting a TD error are given up, and the schedules advance by the
        episodes that ended meanwhile."""
        self.counters.resyncs += 1
        self.warn(f"lost track of the run ({why}); following the bridge from {ob.key}",
                  kind="resync")
        ended = sum(e for e in self.awaiting_td.values())
        self._episodes_over(ended + self.seq.episodes_skipped(ob.key))
        self.seq.resync()
        self.buffer, self.awaiting_td, self._asked = {ob.key: ob}, {}, (None, {})
        self._process()

    def _check_range(self, ob: P.Observation) -> P.Observation:
        """An observation more than ``out_of_range_margin`` range widths outside
        [obs_low, obs_high] is counted ``out_of_range``, then clipped to the bounds or rejected
        (``out_of_range``); values inside the margin go to the layers as they are (eq. 1 scales
        and clips them).  Clipping is summarised in an INFO line at most every minute."""
        if self.stage.bounds is None:
            return ob
        if self._range is None:
            lo, hi = self.stage.bounds
            m = self.settings.out_of_range_margin * (hi - lo)
            self._range = (lo - m, hi + m)
        x = np.asarray(ob.x, dtype=np.float64)
        far = (x < self._range[0]) | (x > self._range[1])
        if not far.any():
            return ob
        lo, hi = self.stage.bounds
        self.counters.add("out_of_range")
        i = int(np.flatnonzero(far)[0])
        what = (f"observation {ob.key}: x[{i}] = {x[i]:.6g} is more than"
                f" {self.settings.out_of_range_margin:g} range widths outside [{lo[i]:.6g},"
                f" {hi[i]:.6g}]")
        if self.settings.out_of_range == "reject":
            raise P.ProtocolError(what + " (out_of_range: reject)")
        self._summarise_range(what)
        return dataclasses.replace(ob, x=np.clip(x, lo, hi).tolist())

    def _summarise_range(self, what: str) -> None:
        last, count, first = self._range_report
        first = first or what
        now = time.monotonic()
        total = int(self.counters.extra["out_of_range"])
        if last and now - last < RANGE_SUMMARY_PERIOD:
            self._range_report = (last, count, first)
            return
        self.get_logger().info(f"{total - count} observation(s) far out of range clipped to the"
                               f" bounds (out_of_range: clip) since the last such line; the first:"
                               f" {first} (counted on /diagnostics as out_of_range)")
        self._range_report = (now, total, "")

    def _give_up_td(self) -> None:
        """Lock-step: the bridge sent a step we hold a second time after our spike went out
        again for its first copy, and the TD error we wait for still has not come: its sender
        cannot send it (an actor_critic restarted without the step's reward).  Go on without
        it, as actor_critic does with a lost spike: count it ``td_missed``, learn nothing."""
        for k, ended in list(self.awaiting_td.items()):
            self.counters.add("td_missed")
            self.warn(f"no TD error for step {k} after asking again (actor_critic restarted?);"
                      " going on without it")
            if ended:
                self._episode_over()
        self.awaiting_td.clear()
        self._asked = (None, {})
        self._process()

    def _resend_spike(self) -> None:
        for pub, m in self.last_spike:
            pub.publish(m)
        if self.last_spike:
            self.counters.resent += 1

    def _process(self) -> None:
        while self.stage is not None and self.buffer and not self.draining:
            if self.lock_step:
                if self.awaiting_td:
                    return
                key = self.seq.expected if self.seq.last is not None else min(self.buffer)
                ob = self.buffer.pop(key, None)
                if ob is None:
                    return
            else:
                key = max(self.buffer)
                ob = self.buffer.pop(key)
                skipped = self.seq.skipped(key)
                self.counters.dropped += skipped
                if self.seq.last is not None and key[0] > self.seq.last[0]:
                    self._cross_episodes(key)
            self._cluster(ob)

    def settings_changed(self, attrs: set[str]) -> None:
        if "cfg" in attrs and self.stage is not None:
            self.stage.reconfigure(self._effective(self.cfg))
        if "settings" in attrs:
            self._range = None  # out_of_range_margin may have changed
            if self.stage is not None:
                self.stage.learning = self.settings.learning

    def _cluster(self, ob: P.Observation) -> None:
        try:
            ob = self._check_range(ob)  # once per step taken (not per re-sent copy)
            winner = int(self.stage.step(np.asarray([ob.x]))[0])
        except StateError as exc:
            # answered, so lock-step goes on: actor_critic learns nothing from a SKIP spike
            self.counters.add("state_refused")
            self.warn(f"observation {ob.key}: {exc}; answered with a skip spike",
                      kind="state refused")
            winner = P.SKIP
        except ValueError as exc:  # ProtocolError is one
            self.reject(exc, "observation")
            return
        e, t = ob.key
        out = [(self.spike_pub, self._c_spike.encode([self.run_id, e, t, winner]))]
        if self._c_first is not None and winner != P.SKIP:
            out.append((self.first_pub, self._c_first.encode(
                [self.run_id, e, t, *self.stage.first_layer_winners()[0].tolist()])))
        for pub, m in out:
            self.send(pub, m)
        self.last_spike = out
        self.last_data = tuple(ob.x)
        self.counters.steps += 1
        self.seq.advance(ob.key, ob.ended)
        self.awaiting_td[ob.key] = ob.ended
        if len(self.awaiting_td) > MAX_AWAITING:  # given up on: counted as any TD error missed
            self.awaiting_td.pop(min(self.awaiting_td))
            self.counters.add("td_missed")

    def _cross_episodes(self, key: P.Key) -> None:
        """Free-running, a step ``key`` of a later episode: an episode whose end was clustered
        but whose TD error has not come is over (counted ``late``), and so is every episode whose
        end was never clustered (its observation was dropped)."""
        for k in [k for k, ended in self.awaiting_td.items() if ended and k[0] < key[0]]:
            del self.awaiting_td[k]
            self._episode_over()
            self.counters.late += 1
        self._episodes_over(self.seq.episodes_skipped(key))

    def _episode_over(self) -> None:
        self.stage.end_episode(np.ones(1, dtype=np.bool_))
        self.counters.episodes += 1
        self.maybe_periodic_save(self.counters.episodes)

    def _episodes_over(self, n: int) -> None:
        """``n`` episodes ended that this node did not see to their end (traces cleared,
        schedules advanced by each, at most :data:`MAX_SCHEDULE_JUMP`)."""
        for _ in range(min(n, MAX_SCHEDULE_JUMP)):
            self._episode_over()

    def _on_td(self, msg: Any) -> None:
        if self.stage is None:
            self.counters.add("early")
            return
        key, delta = P.decode_td(self._c_td.decode(msg), self.run_id)
        if key not in self.awaiting_td:
            if key == self.last_td:
                self.counters.duplicate += 1
            elif self.seq.last is not None and key <= self.seq.last:
                self.counters.late += 1  # clustered, but its episode or turn is already over
            else:
                self.reject(f"TD error for step {key}, which was not clustered", "td_error")
            return
        if self.lock_step and key != self.seq.last:
            self.counters.stale += 1
            return
        if key != self.seq.last:
            self.counters.late += 1
        ended = self.awaiting_td.pop(key)
        while self.awaiting_td:  # older ones will never be applied (keys come in step order)
            k = next(iter(self.awaiting_td))
            if k > key:
                break
            del self.awaiting_td[k]
            self.counters.add("td_missed")
        try:
            self.stage.modulate(np.asarray([delta]))
        except StateError as exc:
            self.counters.add("state_refused")
            self.warn(f"TD error {key}: {exc}", kind="td state refused")
        self.last_td = key
        if ended:
            self._episode_over()
        self._process()

    def busy(self) -> bool:
        return self.configured and self.lock_step and bool(self.awaiting_td)

    def status(self) -> tuple[int, str, dict[str, Any]]:
        if self.stage is None:
            return 1, "waiting for env_info", {"run": self.run_id or 0}
        r = self.stage.rates[:, 0]
        level, text = 0, f"run {self.run_id}, step {self.seq.last}"
        if not self.stage.learning:
            text += " (learning off)"
        return level, text, {"run": self.run_id, "eta": float(r[0]), "eta_th": float(r[1]),
                             "theta_open": float(r[2]),
                             "schedule_episode": int(self.stage.episode[0]),
                             "learning": self.stage.learning,
                             # clustered steps (not an episode's last) whose TD error has not
                             # come (yet): not counted td_missed
                             "awaiting_td": sum(not e for e in self.awaiting_td.values())}

    # -- checkpoint ------------------------------------------------------------------------------
    def _save(self, path: Path) -> Path | None:
        if self.stage is None:
            return None
        arrays, meta = clustering_state(self.stage)
        return save_arrays(path, arrays, {**meta, "kind": "clustering_node", "run": self.run_id,
                                          "last_step": list(self.seq.last or ())})


def main(args: list[str] | None = None) -> int:
    return run(ClusteringNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
