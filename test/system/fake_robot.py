"""A fake robot for the robot-wiring test: a slider on a line of cells 0..N that must reach N.

Publishes ``joint_states`` (sensor_msgs/JointState, joint ``slider``, position x/N),
``robot_reward`` (std_msgs/Float64: 1 on reaching the goal, else 0) and ``goal_reached``
(std_msgs/Bool); takes ``cmd`` (std_msgs/Int32: 0 = one cell left, 1 = one cell right) and
``reset`` (std_msgs/Empty: back to cell 0).  It answers every command with its new state (and
repeats its state, and goal_reached, every second while no command or reset comes, as a robot's
state stream would; not more often, so a learner slowed by a busy machine gets no extra steps).  The
known solution: always right, N steps per episode.

    python fake_robot.py [N]      (ROS_DOMAIN_ID etc. from the environment)
"""

from __future__ import annotations

import signal
import sys
import threading
import time

import rclpy
from rclpy.qos import qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty, Float64, Int32


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    node = rclpy.create_node("fake_robot")
    js = node.create_publisher(JointState, "joint_states", qos_profile_sensor_data)
    rew = node.create_publisher(Float64, "robot_reward", qos_profile_sensor_data)
    done = node.create_publisher(Bool, "goal_reached", qos_profile_sensor_data)
    state = {"x": 0, "last": 0.0}

    def publish(reward: float, goal: bool) -> None:
        rew.publish(Float64(data=reward))
        done.publish(Bool(data=goal))
        msg = JointState(name=["slider"], position=[state["x"] / n], velocity=[0.0], effort=[0.0])
        msg.header.stamp = node.get_clock().now().to_msg()
        js.publish(msg)
        state["last"] = time.monotonic()

    def on_cmd(msg: Int32) -> None:
        if state["x"] >= n:
            return  # at the goal: wait for the reset
        state["x"] = max(0, state["x"] + (1 if msg.data == 1 else -1))
        goal = state["x"] >= n
        publish(1.0 if goal else 0.0, goal)

    def on_reset(_: Empty) -> None:
        state["x"] = 0
        publish(0.0, False)

    def keepalive() -> None:  # also at the goal, waiting for its reset: the goal_reached that
        # went with the last state may have come after it, and then ends the episode at this one
        if time.monotonic() - state["last"] > 1.0:
            publish(0.0, state["x"] >= n)

    node.create_subscription(Int32, "cmd", on_cmd, 10)
    node.create_subscription(Empty, "reset", on_reset, 10)
    node.create_timer(0.25, keepalive)
    try:
        while not stop.is_set():
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
