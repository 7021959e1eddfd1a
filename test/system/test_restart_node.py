"""Kill and restart a node in the middle of a lock-step run: clustering resumes from its
checkpoint, the bridge's re-send recovers the steps lost meanwhile, and learning goes on; a
restarted env_bridge of the run is followed by its new instance."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from test.rosutil import ROOT, Diag, node_proc, ros_env, stop

pytestmark = pytest.mark.ros


def test_restarted_clustering_node_resumes(ros, tmp_path):
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    preset = ROOT / "config" / "cart_pole.yaml"
    ckpt = tmp_path / "clustering.npz"
    common = {"diagnostics_period": 0.2}
    bridge = node_proc("env_bridge", env, preset, {**common, "action_timeout": 0.3},
                       tmp_path / "env_bridge.log")
    actor = node_proc("actor_critic", env, preset, common, tmp_path / "actor_critic.log")
    clus = node_proc("clustering", env, preset, {**common, "checkpoint_path": str(ckpt)},
                     tmp_path / "clustering.log")
    procs = [bridge, actor, clus]
    status = Diag(ros).last  # each node's newest /diagnostics values

    def steps(node="/env_bridge"):
        return float(status.get(node, {}).get("steps", 0))

    try:
        ros.wait(lambda: steps() > 300, 60, what="300 steps")
        assert stop([clus]) == [0]
        assert ckpt.is_file()
        before = steps()
        clus = node_proc("clustering", env, preset, {**common, "checkpoint_path": str(ckpt)},
                         tmp_path / "clustering2.log")
        procs[2] = clus
        status.pop("/clustering", None)  # from here on, only the restarted node's reports

        def resumed() -> bool:
            clus_status = status.get("/clustering", {})  # the new process's, not the old one's
            if clus_status.get("pid") != str(clus.pid):  # last report, sent as it exited
                return False
            return (steps() > before + 300
                    and float(clus_status.get("schedule_episode", 0)) > 0)

        try:
            ros.wait(resumed, 60,
                     what="300 more steps and the restarted clustering's diagnostics")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; status {status}") from None
        ros.wait(lambda: "restored" in (tmp_path / "clustering2.log").read_text(), 10,
                 what="the restarted clustering's 'restored' line")
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0], [p.read_text()[-1500:] for p in sorted(tmp_path.glob("*.log"))]


def test_a_restarted_bridge_is_followed_by_its_instance_and_counted(ros, tmp_path):
    """env_bridge stopped and started again with the run's id in the middle of a lock-step
    run: both learners know the new process by its instance and fresh env_info (not by a
    step (0, 0)), count it ``restarts`` once, and take its stream: it steps on at once."""
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    preset = ROOT / "config" / "cart_pole.yaml"
    common = {"diagnostics_period": 0.2, "run_id": 616161}
    procs = [node_proc(n, env, preset, common, tmp_path / f"{n}.log")
             for n in ("env_bridge", "clustering", "actor_critic")]
    status = Diag(ros).last

    def value(node: str, key: str) -> float:
        return float(status.get(node, {}).get(key, 0))

    try:
        ros.wait(lambda: value("/env_bridge", "steps") > 300, 60, what="300 steps")
        assert stop([procs[0]]) == [0]
        procs[0] = node_proc("env_bridge", env, preset, common, tmp_path / "env_bridge2.log")
        status.pop("/env_bridge", None)
        ros.wait(lambda: status.get("/env_bridge", {}).get("pid") == str(procs[0].pid)
                 and value("/env_bridge", "steps") > 300, 60,
                 what="300 steps of the restarted bridge")
        for n in ("/clustering", "/actor_critic"):
            ros.wait(lambda n=n: value(n, "restarts") == 1, 10, what=f"{n} counting the restart")
            assert value(n, "rejected") == 0 and value(n, "foreign") == 0, status.get(n)
    finally:
        codes = stop(procs)
    assert codes == [0, 0, 0], [p.read_text()[-1500:] for p in sorted(tmp_path.glob("*.log"))]
