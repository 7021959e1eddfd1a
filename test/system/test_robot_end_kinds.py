"""A robot's ends keep their kind (real processes, the test robot with a time limit of 8 steps,
the documented recipe: ``end_reward: "== 0"`` for the fall, ``end_topic`` truncated for the
time limit): every fall is a terminated episode and every time limit a truncated one, for a
robot that publishes its final state and for one that does not (a lost or late fall used to
become a time limit)."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from std_msgs.msg import Float64MultiArray

from feast_rl_ros.nodes.common import LOOP_QOS
from test.system.test_robot import NS, run_pipeline, variant

pytestmark = pytest.mark.ros
LIMIT = 8


@pytest.mark.parametrize("bridge, robot_args", [
    ({}, ()),
    ({"final_state": "not_published"}, ("--final-state", "no")),
], ids=["final state published", "final state not published"])
def test_falls_are_terminated_and_time_limits_truncated(ros, tmp_path, bridge, robot_args):
    ends: dict[int, tuple[int, bool, bool]] = {}  # episode -> (step, terminated, truncated)

    def on_obs(m) -> None:
        _, e, t, term, trunc = m.data[:5]
        if term or trunc:
            ends[int(e)] = (int(t), bool(term), bool(trunc))

    ros.node("end_watch").create_subscription(Float64MultiArray, f"/{NS}/observation", on_obs,
                                              LOOP_QOS)
    run, (robot_lengths, _, _), _ = run_pipeline(
        tmp_path, variant(tmp_path, **bridge), 16, ros.ctx.get_domain_id(), "--limit",
        str(LIMIT), *robot_args, ros=ros)
    seen = {e: ends[e] for e in range(1, len(run.lengths)) if e in ends}  # the first: any start
    assert len(seen) >= 8, (ends, run.lengths)
    kinds = {e: ("truncated" if trunc else "terminated") for e, (_, term, trunc) in seen.items()}
    print("lengths", run.lengths, "robot", robot_lengths, "kinds", kinds)
    for e, (_, term, trunc) in seen.items():
        assert term != trunc, (e, seen[e])
        if trunc:
            assert run.lengths[e] == LIMIT, (e, run.lengths[e], kinds)
        if run.lengths[e] < LIMIT:
            assert term, (e, run.lengths[e], kinds)
    assert "terminated" in kinds.values() and "truncated" in kinds.values(), kinds
