"""Start the three feast_rl_ros nodes on a robot's topics, in the namespace ``agent``, on a ROS 2
install: the preset ``robot_example`` (the test robot of docs/robots.md) or your robot's.

    ros2 run feast_rl_ros pole_robot &      # or your robot's driver
    ros2 launch feast_rl_ros robot.launch.py
    ros2 launch feast_rl_ros robot.launch.py params_file:=my_robot.yaml namespace:=agent1 \\
        run_id:=7 use_sim_time:=true

Ctrl-C stops the three nodes; the bridge's last command to the robot is the neutral one.
Without a ROS install (PyPI wheels, no launch):
`feast-rl pipeline --preset config/robot_example.yaml --namespace agent`.
"""

from feast_rl_ros.launch_description import preset_launch_description


def generate_launch_description():
    return preset_launch_description("robot_example", namespace="agent")
