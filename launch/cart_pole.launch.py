"""Start the three feast_rl_ros nodes with the `cart_pole` preset on a ROS 2 install.

    ros2 launch feast_rl_ros cart_pole.launch.py
    ros2 launch feast_rl_ros cart_pole.launch.py seed:=3 namespace:=agent1 params_file:=my.yaml

Without a ROS install (PyPI wheels, no launch): `feast-rl pipeline --preset cart_pole`.
"""

from feast_rl_ros.launch_description import preset_launch_description


def generate_launch_description():
    return preset_launch_description("cart_pole")
