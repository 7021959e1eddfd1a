"""A learner node with a fault gate inside its own process, for test_faults.

    python test/system/gated_node.py clustering|actor_critic --ros-args ...   (FEAST_GATE_DIR set)

The node is the package's own (``feast_rl_ros.nodes.<name>``, run as ``python -m`` runs it), with
one change: its loop input (``observation`` for clustering, ``reward`` for actor_critic) passes a
gate first.  Once the test writes a rule to ``FEAST_GATE_DIR/rule.json``
(``{"from_episode": e, "min_step": t, "ended": b}``), the gate holds every message from the first
step the rule picks, and writes that step to ``held.json``: the test can then kill the node at a
known step, having learned everything before it and nothing of it.  The gate lives in the
node's process because a relay in another process would be a stranger to the node: it takes
loop messages only from its run's own peers.
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path
from typing import Any

GATED = {"clustering": ("ClusteringNode", "_on_obs", 3),
         "actor_critic": ("ActorCriticNode", "_on_reward", 4)}
"""node -> its class, the method its loop input goes to, the index of the message's flags."""


def picks(rule: dict[str, Any], key: tuple[int, int], ended: bool) -> bool:
    return key[0] >= rule["from_episode"] and ended == rule["ended"] and \
        key[1] >= rule.get("min_step", 0)


def install(name: str, gate: Path) -> None:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    cls_name, method, flags = GATED[name]
    cls = getattr(importlib.import_module(f"feast_rl_ros.nodes.{name}"), cls_name)
    original = getattr(cls, method)
    held: list[tuple[int, int]] = []

    def gated(self: Any, msg: Any) -> None:
        if held:
            return  # held: lost, as they would be with the process the test kills
        rule_file = gate / "rule.json"
        if rule_file.exists():
            d = deserialize_message(msg, Float64MultiArray).data
            key, ended = (int(d[1]), int(d[2])), bool(d[flags] or d[flags + 1])
            if picks(json.loads(rule_file.read_text()), key, ended):
                held.append(key)
                tmp = gate / "held.tmp"
                tmp.write_text(json.dumps(list(key)))
                tmp.replace(gate / "held.json")
                return
        original(self, msg)

    setattr(cls, method, gated)


def main() -> int:
    name = sys.argv[1]
    install(name, Path(os.environ["FEAST_GATE_DIR"]))
    module = importlib.import_module(f"feast_rl_ros.nodes.{name}")
    return module.main(sys.argv[2:])


if __name__ == "__main__":
    raise SystemExit(main())
