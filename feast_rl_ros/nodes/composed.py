"""``composed``: the three nodes in one process, on one executor (as a ROS component container
holds several nodes), for high-rate robots.

The same :class:`~feast_rl_ros.nodes.env_bridge.EnvBridge`,
:class:`~feast_rl_ros.nodes.clustering.ClusteringNode` and
:class:`~feast_rl_ros.nodes.actor_critic.ActorCriticNode` as the separate processes, with the same
parameters, topics and protocol (their messages still go through the middleware, so
``ros2 topic echo`` sees every one); only the processes differ: one interpreter, one executor and
one stall watch instead of three, and no process switch between the stages of a step.  The
separate processes stay the default (a learner's crash or pause then cannot take the bridge with
it); ``feast-rl pipeline --composed`` and ``bench/bench_pipeline.py`` run this one.

    python -m feast_rl_ros.nodes.composed --ros-args --params-file config/cart_pole.yaml

Parameters given with ``-p`` apply to every node that declares them (``seed``, ``run_id``);
a parameter only one node has goes into a parameter file under that node's name.
"""

from __future__ import annotations

from .actor_critic import ActorCriticNode
from .clustering import ClusteringNode
from .env_bridge import EnvBridge
from .process import run_nodes

NODES = (EnvBridge, ClusteringNode, ActorCriticNode)


def main(args: list[str] | None = None) -> int:
    return run_nodes(NODES, args)


if __name__ == "__main__":
    raise SystemExit(main())
