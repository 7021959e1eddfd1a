"""Start the three feast_rl_ros nodes with the `cart_pole` preset on a ROS 2 install.

    ros2 launch feast_rl_ros cart_pole.launch.py
    ros2 launch feast_rl_ros cart_pole.launch.py seed:=3 namespace:=agent1 params_file:=my.yaml

`env_bridge`, `clustering` and `actor_critic` (node names = executable names) read the preset
`share/feast_rl_ros/config/cart_pole.yaml` (or `params_file`); `seed` overrides every node's
seed, and a `namespace` runs several agents side by side (all topics are relative).  Without a
ROS install (PyPI wheels, no launch): `feast-rl pipeline --preset cart_pole`.
"""

from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

PRESET = "cart_pole"
NODES = ("env_bridge", "clustering", "actor_critic")


def generate_launch_description() -> LaunchDescription:
    default_params = PathJoinSubstitution([FindPackageShare("feast_rl_ros"), "config", PRESET + ".yaml"])
    params_file = LaunchConfiguration("params_file")
    seed = ParameterValue(LaunchConfiguration("seed"), value_type=int)
    nodes = [
        Node(package="feast_rl_ros", executable=name, name=name,
             namespace=LaunchConfiguration("namespace"),
             parameters=[params_file, {"seed": seed}], output="screen", emulate_tty=True)
        for name in NODES
    ]
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS parameter file with env_bridge/clustering/actor_critic"),
        DeclareLaunchArgument("seed", default_value="0", description="seed of every node"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the three nodes"),
        *nodes,
    ])
