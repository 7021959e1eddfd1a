"""`ros2 param set` on running nodes (three processes): accepted values act at the next step,
bad ones are refused with a reason; every node reports on /diagnostics."""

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

        def on_diag(msg):
            for st in msg.status:
                status[st.hardware_id] = {kv.key: kv.value for kv in st.values}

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
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0], [p.read_text()[-2000:] for p in sorted(tmp_path.glob("*.log"))]


def test_domain_helper():
    assert 1 <= domain_id() <= 232
