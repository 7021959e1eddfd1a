"""`ros2 param set` on running nodes (three processes): accepted values are in effect when
accepted, bad ones are refused with a reason; every node reports on /diagnostics."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter

from test.rosutil import ROOT, domain_id, node_proc, ros_env, stop

pytestmark = pytest.mark.ros


def test_live_parameter_change_and_diagnostics(ros, tmp_path):
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    preset = ROOT / "config" / "cart_pole.yaml"
    procs = [node_proc(n, env, preset, {"diagnostics_period": 0.2}, tmp_path / f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")]
    try:
        me = ros.node("tester")
        status: dict[str, dict[str, str]] = {}
        said: dict[str, str] = {}  # the newest status message of each node

        def on_diag(msg):
            for st in msg.status:
                status[st.hardware_id] = {kv.key: kv.value for kv in st.values}
                said[st.hardware_id] = st.message

        me.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        ros.wait(lambda: all(float(status.get(f"/{n}", {}).get("steps", 0)) > 50
                             for n in ("env_bridge", "clustering", "actor_critic")), 60,
                 what="all three nodes stepping")
        for key in ("steps", "episodes", "rejected", "late", "duplicate", "steps_per_s"):
            assert key in status["/clustering"]
        get = me.create_client(GetParameters, "/clustering/get_parameters")
        v = ros.call(get, GetParameters.Request(names=["theta_open", "eta"])).values
        assert (v[0].double_value, v[1].double_value) == (1e-3, 1e-3)  # from the preset file

        def set_(node, **kw):
            cli = me.create_client(SetParameters, f"/{node}/set_parameters")
            req = SetParameters.Request(parameters=[Parameter(k, value=x).to_parameter_msg()
                                                    for k, x in kw.items()])
            return ros.call(cli, req).results

        assert all(r.successful for r in set_("clustering", eta_decay_factor=1.0, eta=0.002))
        assert all(r.successful for r in set_("actor_critic", epsilon_min=0.5,
                                              epsilon_decay_episodes=0.0))
        ros.wait(lambda: status["/clustering"].get("eta") == "0.002"
                 and status["/actor_critic"].get("epsilon") == "0.5", 20,
                 what="the new eta and epsilon in use")
        r = set_("clustering", eta=-0.1)[0]
        assert not r.successful and "out of range" in r.reason.lower()
        r = set_("clustering", n_neurons=[10])[0]
        assert not r.successful and "read-only" in r.reason.lower()
        r = set_("actor_critic", epsilon_decay_mode="cosine")[0]
        assert not r.successful and "must be one of" in r.reason
        assert status["/clustering"]["eta"] == "0.002"
        assert float(status["/clustering"]["rejected"]) == 0

        # reward_limit governs the next reward at once: CartPole's rewards of 1 are beyond 0.5,
        # so every step is skipped (answered, nothing learned) and the loop goes on; set back
        # (an integer for the decimal, as a file may give it), the skips end at once (they used
        # to go on for ever: settings were applied at a next step that never came)
        def num(node: str, key: str) -> float:
            return float(status[f"/{node}"].get(key, 0))

        def reports(n: int = 2) -> None:  # n fresh reports of the bridge's steps
            for _ in range(n):
                steps = num("env_bridge", "steps")
                ros.wait(lambda steps=steps: num("env_bridge", "steps") > steps, 20,
                         what="the bridge stepping")

        r = set_("actor_critic", reward_limit="high")[0]
        assert not r.successful and "a decimal number (double)" in r.reason and \
            "a string" in r.reason, r.reason
        skipped = num("actor_critic", "skipped")
        assert all(x.successful for x in set_("actor_critic", reward_limit=0.5))
        ros.wait(lambda: num("actor_critic", "skipped") > skipped + 20, 20,
                 what="steps beyond reward_limit 0.5 skipped")
        steps = num("env_bridge", "steps")
        ros.wait(lambda: num("env_bridge", "steps") > steps + 50, 20,
                 what="the loop going on while every step is skipped")
        assert all(x.successful for x in set_("actor_critic", reward_limit=1000000))
        reports()
        skipped, rejected = num("actor_critic", "skipped"), num("actor_critic", "rejected")
        assert rejected > 0  # each reward beyond the limit was counted a refusal too
        steps = num("env_bridge", "steps")
        ros.wait(lambda: num("env_bridge", "steps") > steps + 100, 20, what="steps after the set back")
        assert num("actor_critic", "skipped") == skipped, "still skipping after the set back"
        assert num("actor_critic", "rejected") == rejected

        # value_limit governs the next report at once: below the weights' size, the learner is
        # said to diverge; set back, it is not
        assert all(x.successful for x in set_("actor_critic", value_limit=1e-12))
        ros.wait(lambda: "the learner diverges" in said.get("/actor_critic", "")
                 and "value_limit 1e-12" in said["/actor_critic"], 10,
                 what="the divergence report under value_limit 1e-12")
        assert all(x.successful for x in set_("actor_critic", value_limit=1e9))
        ros.wait(lambda: "diverges" not in said.get("/actor_critic", "diverges"), 10,
                 what="no divergence report after the set back")
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0], [p.read_text()[-2000:] for p in sorted(tmp_path.glob("*.log"))]


def test_domain_helper():
    assert 1 <= domain_id() <= 232
