"""The installed commands: what `ros2 run feast_rl_ros <name>` and the venv's bin/ start."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _console_scripts() -> dict[str, str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "entry_points":
            scripts = ast.literal_eval(node.value)["console_scripts"]
            return dict(s.split(" = ") for s in scripts)
    raise AssertionError("setup.py has no entry_points")


def test_every_command_of_the_docs_is_installed_and_resolves():
    """feast-rl, the three nodes, the three composed in one process and the docs' test robot
    (docs/robots.md's first example on a colcon build: ``ros2 run feast_rl_ros pole_robot``) are
    console scripts of functions that exist."""
    scripts = _console_scripts()
    assert set(scripts) == {"feast-rl", "env_bridge", "clustering", "actor_critic", "composed",
                            "pole_robot"}
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name
    assert "ros2 run feast_rl_ros pole_robot" in (ROOT / "docs" / "robots.md").read_text()
    assert "ros2 run feast_rl_ros feast-rl" in (ROOT / "README.md").read_text()
    assert "ros2 run feast_rl_ros composed" in (ROOT / "README.md").read_text()


def test_every_ros_package_the_code_imports_is_a_dependency_in_package_xml():
    """On a colcon build rosdep installs what package.xml names: each ROS interface package
    imported anywhere in the package (``from X.msg import ...``, ``.srv``, ``rclpy.lifecycle``'s
    lifecycle_msgs) is an ``exec_depend``."""
    import re

    deps = set(re.findall(r"<exec_depend>([^<]+)</exec_depend>", (ROOT / "package.xml").read_text()))
    used: set[str] = set()
    for path in [*(ROOT / "feast_rl_ros").rglob("*.py"), *(ROOT / "msg_adapters").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                top, _, rest = node.module.partition(".")
                if rest in ("msg", "srv", "action") or top == "rclpy":
                    used.add(top)
                if node.module == "rclpy.lifecycle":
                    used.add("lifecycle_msgs")
    assert used, "no ROS import found: the scan is broken"
    assert used - deps == set(), f"imported but not in package.xml: {sorted(used - deps)}"
