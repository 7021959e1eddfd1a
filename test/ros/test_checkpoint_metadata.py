"""A node whose checkpoint's metadata is deep JSON, or edited: it stops with a FATAL line naming
the file (exit code 2), instead of waiting for env_info for ever (issue 16)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.parameter import Parameter
from std_msgs.msg import String

from feast_rl_ros.core.actor_critic import ActorCriticConfig
from feast_rl_ros.core.agent import ActorCriticStage, ClusteringStage
from feast_rl_ros.core.checkpoint import actor_critic_state, clustering_state
from feast_rl_ros.core.clustering import ClusteringConfig
from feast_rl_ros.nodes.actor_critic import ActorCriticNode
from test.ros.test_nodes import CP_HIGH, CP_LOW, Peer, clustering, env_info, stage_info

pytestmark = pytest.mark.ros


def _write(path, arrays, meta_text: str) -> None:
    np.savez(path, **arrays, __meta__=np.array(meta_text))


def _deep(meta) -> str:
    return json.dumps(meta)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}"


def test_a_node_checkpoint_with_deep_or_edited_metadata_stops_the_node(ros, tmp_path):
    cs = ClusteringStage(ClusteringConfig(obs_low=CP_LOW, obs_high=CP_HIGH), 4, 1)
    arrays, meta = clustering_state(cs)
    deep = tmp_path / "deep.npz"
    _write(deep, arrays, _deep({**meta, "format": "feast_rl_ros.checkpoint", "version": 1,
                                "kind": "clustering_node"}))
    n = clustering(ros, checkpoint_path=str(deep))
    fatal: list[str] = []
    n._fatal = lambda text, _orig=n._fatal: (fatal.append(text), _orig(text))[1]
    peer = Peer(ros, {"env_info": String, "clustering_info": String}, {})
    peer.pub("env_info", env_info())
    ros.wait(lambda: n.finished, what="refusal of the deep-JSON checkpoint")
    assert n.exit_code == 2 and n.stage is None
    assert fatal and str(deep) in fatal[0] and "corrupted metadata" in fatal[0], fatal

    ac_stage = ActorCriticStage(ActorCriticConfig(), 10, [2], 1)
    arrays, meta = actor_critic_state(ac_stage)
    edited = tmp_path / "edited.npz"
    from feast_rl_ros.core.checkpoint import save_arrays

    save_arrays(edited, arrays, {**meta, "kind": "actor_critic_node", "rng": "not a state"})
    ac = ros.add(ActorCriticNode(context=ros.ctx, parameter_overrides=[
        Parameter("checkpoint_path", value=str(edited))]))
    peer.pub("clustering_info", stage_info())
    ros.wait(lambda: ac.finished, what="refusal of the edited checkpoint")
    assert ac.exit_code == 2 and ac.stage is None
