"""The launch description shared by ``launch/<preset>.launch.py`` (needs ``launch`` and
``launch_ros`` from a ROS 2 install; nothing else in the package imports this module).

The three nodes (node names = executable names; declared as lifecycle nodes, which configure and
activate themselves unless ``autostart:=false`` is given to them) read the preset
``share/feast_rl_ros/config/<preset>.yaml`` or ``params_file``; ``seed`` overrides every node's
seed, a ``namespace`` runs several agents side by side (all topics are relative, and the presets'
``/**/node`` sections apply in any namespace), and all three get one ``run_id`` (drawn when the
launch file is loaded, or given): only this run's messages drive it.  ``composed:=true`` runs
the same three nodes in one process on one executor instead (the ``composed`` executable, for
high-rate robots; its nodes keep their names and configure and activate themselves).
"""

from __future__ import annotations

from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

NODES = ("env_bridge", "clustering", "actor_critic")


def preset_launch_description(preset: str, namespace: str = "") -> LaunchDescription:
    """``env_bridge``, ``clustering`` and ``actor_critic`` with the parameter file of ``preset``
    (``namespace``: the default of the ``namespace`` argument; ``use_sim_time`` for all three)."""
    default_params = PathJoinSubstitution([FindPackageShare("feast_rl_ros"), "config", preset + ".yaml"])
    params_file = LaunchConfiguration("params_file")
    import random

    seed = ParameterValue(LaunchConfiguration("seed"), value_type=int)
    run_id = ParameterValue(LaunchConfiguration("run_id"), value_type=int)
    sim_time = ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool)
    shared = {"seed": seed, "run_id": run_id, "use_sim_time": sim_time}
    composed = LaunchConfiguration("composed")
    nodes = [
        LifecycleNode(package="feast_rl_ros", executable=name, name=name,
                      namespace=LaunchConfiguration("namespace"),
                      parameters=[params_file, shared],
                      output="screen", emulate_tty=True, condition=UnlessCondition(composed))
        for name in NODES
    ]
    nodes.append(Node(package="feast_rl_ros", executable="composed",
                      namespace=LaunchConfiguration("namespace"), parameters=[params_file, shared],
                      output="screen", emulate_tty=True, condition=IfCondition(composed)))
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS parameter file with env_bridge/clustering/actor_critic"),
        DeclareLaunchArgument("seed", default_value="0", description="seed of every node"),
        DeclareLaunchArgument("namespace", default_value=namespace,
                              description="namespace of the three nodes"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="follow /clock (a simulator's time) in all three nodes"),
        DeclareLaunchArgument("run_id", default_value=str(random.SystemRandom().randrange(1, 10**9)),
                              description="the run id of all three nodes (default: drawn now)"),
        DeclareLaunchArgument("composed", default_value="false",
                              description="the three nodes in one process (one executor)"),
        *nodes,
    ])
