"""ament_python package definition: `colcon build` on a ROS 2 install, or `pip install .`."""

from glob import glob

from setuptools import find_packages, setup

package_name = "feast_rl_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["feast_rl_ros", "feast_rl_ros.*", "msg_adapters",
                                    "msg_adapters.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    # ROS client libraries (rclpy, message packages) come from the ROS install or, in the
    # project's venv, from the ROS wheels that `make` installs; they are not listed here.
    install_requires=["setuptools", "numpy", "numba", "gymnasium", "PyYAML", "matplotlib", "tqdm",
                      "scipy"],
    extras_require={
        "test": ["pytest", "hypothesis", "ruff"],
        "baselines": ["torch==2.13.0", "stable-baselines3"],
        "tune": ["optuna"],
    },
    zip_safe=True,
    maintainer="feast_rl_ros developers",
    maintainer_email="feast-rl-ros@users.noreply.invalid",
    description="Neuromorphic actor-critic (Chevtchenko et al.) as a numpy learner and ROS 2 nodes",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "feast-rl = feast_rl_ros.cli:main",
            "env_bridge = feast_rl_ros.nodes.env_bridge:main",
            "clustering = feast_rl_ros.nodes.clustering:main",
            "actor_critic = feast_rl_ros.nodes.actor_critic:main",
            "composed = feast_rl_ros.nodes.composed:main",  # the three in one process
            "pole_robot = feast_rl_ros.robots.pole_robot:main",  # the test robot of docs/robots.md
        ],
    },
)
