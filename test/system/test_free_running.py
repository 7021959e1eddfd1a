"""Free-running: the gym env at a fixed rate, and the robot wiring on a fake robot that the agent
must learn to drive to its goal."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rclpy")

from feast_rl_ros.pipeline import Pipeline, die_with_parent
from test.rosutil import ROOT, domain_id, ros_env

pytestmark = pytest.mark.ros

ROBOT_PARAMS = """\
/**:
  ros__parameters:
    timing: free_running
env_bridge:
  ros__parameters:
    source: topics
    rate_hz: 0.0              # one step per joint_states message (the robot answers each command)
    max_episode_steps: 50
    observation_topics: "[{topic: joint_states, adapter: joint_state, joints: [slider], fields: [position]}]"
    reward_topic: robot_reward
    terminal_topic: goal_reached
    action_topic: cmd
    action_adapter: "{adapter: int32, n_actions: 2}"
    reset_topic: reset
clustering:
  ros__parameters:
    n_neurons: [20]
    obs_low: [0.0]
    obs_high: [1.0]
    eta: 0.01
    theta_open: 0.01
    eta_td: 0.0
actor_critic:
  ros__parameters:
    gamma: 0.9
    epsilon_min: 0.01
    epsilon_decay_episodes: 30.0
"""


def _pipeline(tmp_path: Path, params: Path, episodes: int, monkeypatch) -> tuple[Pipeline, int]:
    d = domain_id()
    for k, v in ros_env(tmp_path, d).items():
        if k.startswith("ROS_"):
            monkeypatch.setenv(k, v)
    lines: list[str] = []
    pipe = Pipeline(params, episodes, 0, d, log_dir=tmp_path / "log", log=lines.append,
                    stall_timeout=30)
    pipe.lines = lines  # type: ignore[attr-defined]
    return pipe, d


def test_fake_robot_learns_to_reach_the_goal(tmp_path, monkeypatch):
    params = tmp_path / "robot.yaml"
    params.write_text(ROBOT_PARAMS)
    pipe, d = _pipeline(tmp_path, params, 60, monkeypatch)
    robot = subprocess.Popen([sys.executable, str(ROOT / "test" / "system" / "fake_robot.py"), "5"],
                             env=ros_env(tmp_path, d), start_new_session=True,
                             preexec_fn=die_with_parent)
    try:
        run = pipe.run()
    finally:
        robot.send_signal(2)
        robot.wait(timeout=10)
    assert run.exit_codes == {"env_bridge": 0, "clustering": 0, "actor_critic": 0}, pipe.lines
    lengths = run.lengths
    assert len(lengths) == 60
    first, last = sum(lengths[:10]) / 10, sum(lengths[-10:]) / 10
    assert last <= 6.0, lengths   # the optimum is 5 steps (always right)
    assert first > last + 3, lengths


def test_free_running_gym_env(tmp_path, monkeypatch):
    params = tmp_path / "fr.yaml"
    params.write_text((ROOT / "config" / "cart_pole.yaml").read_text()
                      + "\n/**:\n  ros__parameters:\n    timing: free_running\n")
    pipe, _ = _pipeline(tmp_path, params, 5, monkeypatch)
    pipe.node_params = {"env_bridge": {"rate_hz": 200.0}}
    run = pipe.run()
    assert run.exit_codes == {"env_bridge": 0, "clustering": 0, "actor_critic": 0}, pipe.lines
    assert len(run.lengths) == 5 and min(run.lengths) >= 8
