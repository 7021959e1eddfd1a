"""The launch files (launch / launch_ros are not on PyPI): they parse, and with stand-in modules
their description starts the three executables with their preset."""

from __future__ import annotations

import ast
import importlib.util
import sys
import types
from pathlib import Path

import pytest

from feast_rl_ros.config import preset_names

ROOT = Path(__file__).resolve().parents[2]
PRESETS = ("mountain_car", "cart_pole", "acrobot", "acrobot_single_layer")


class _Rec:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


@pytest.fixture
def fake_launch(monkeypatch):
    mods = {
        "launch": {"LaunchDescription": _Rec},
        "launch.actions": {"DeclareLaunchArgument": _Rec},
        "launch.conditions": {"IfCondition": _Rec, "UnlessCondition": _Rec},
        "launch.substitutions": {"LaunchConfiguration": _Rec, "PathJoinSubstitution": _Rec},
        "launch_ros": {},
        "launch_ros.actions": {"LifecycleNode": _Rec, "Node": _Rec},
        "launch_ros.parameter_descriptions": {"ParameterValue": _Rec},
        "launch_ros.substitutions": {"FindPackageShare": _Rec},
    }
    for name, attrs in mods.items():
        m = types.ModuleType(name)
        for k, v in attrs.items():
            setattr(m, k, v)
        monkeypatch.setitem(sys.modules, name, m)
    monkeypatch.delitem(sys.modules, "feast_rl_ros.launch_description", raising=False)


@pytest.mark.parametrize("launch_file, preset", [(p, p) for p in PRESETS]
                         + [("robot", "robot_example")])
def test_launch_file(launch_file, preset, fake_launch):
    path = ROOT / "launch" / f"{launch_file}.launch.py"
    ast.parse(path.read_text())
    assert preset in preset_names()
    spec = importlib.util.spec_from_file_location(f"launch_{preset}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    desc = mod.generate_launch_description()
    entities = desc.args[0]
    nodes = [e for e in entities if e.kwargs.get("package") == "feast_rl_ros"]
    # composed:=true runs the one process in their place, with the same parameters
    *nodes, composed = nodes
    assert composed.kwargs["executable"] == "composed" and "name" not in composed.kwargs
    assert composed.kwargs["parameters"][1] is nodes[0].kwargs["parameters"][1]
    assert {type(n.kwargs["condition"]).__name__ for n in nodes} == {"_Rec"}
    assert composed.kwargs["condition"].args[0] is nodes[0].kwargs["condition"].args[0]
    assert [n.kwargs["executable"] for n in nodes] == ["env_bridge", "clustering", "actor_critic"]
    assert all(n.kwargs["name"] == n.kwargs["executable"] for n in nodes)
    default = next(e for e in entities if e.args and e.args[0] == "params_file").kwargs["default_value"]
    assert default.args[0][1:] == ["config", f"{preset}.yaml"]
    assert (ROOT / "config" / f"{preset}.yaml").is_file()
    # one run id for the three nodes, drawn when the file is loaded
    run_ids = {id(n.kwargs["parameters"][1]["run_id"]) for n in nodes}
    assert len(run_ids) == 1
    arg = next(e for e in entities if e.args and e.args[0] == "run_id")
    assert 1 <= int(arg.kwargs["default_value"]) < 10**9
    args = {e.args[0]: e.kwargs for e in entities if e.args and isinstance(e.args[0], str)}
    assert {"params_file", "seed", "namespace", "run_id", "use_sim_time", "composed"} <= set(args)
    assert args["composed"]["default_value"] == "false"
    assert args["namespace"]["default_value"] == ("agent" if launch_file == "robot" else "")
    assert all("use_sim_time" in n.kwargs["parameters"][1] for n in nodes)


def test_every_executable_is_installed():
    text = (ROOT / "setup.py").read_text()
    for name in ("env_bridge", "clustering", "actor_critic", "composed"):
        assert f"{name} = feast_rl_ros.nodes.{name}:main" in text
