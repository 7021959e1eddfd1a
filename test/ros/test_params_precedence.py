"""Parameter files reach a node under any namespace, and -p beats every section of every file.

Real node processes (``python -m feast_rl_ros.nodes.clustering --ros-args ...``) queried through
their parameter service, as ``ros2 param get`` does."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("rclpy")

from rcl_interfaces.srv import GetParameters

from feast_rl_ros.config import load_preset, set_overrides
from feast_rl_ros.pipeline import die_with_parent
from test.rosutil import ROOT, ros_env, stop

pytestmark = pytest.mark.ros


def get_params(ros, node_fqn: str, names: list[str]) -> list:
    me = ros.node("asker")
    cli = me.create_client(GetParameters, f"{node_fqn}/get_parameters")
    values = ros.call(cli, GetParameters.Request(names=names), timeout=30).values
    ros.remove(me)
    return values


def start(ros, tmp_path, args: list[str], name: str = "clustering") -> subprocess.Popen:
    env = ros_env(tmp_path, ros.ctx.get_domain_id())
    log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
    return subprocess.Popen([sys.executable, "-m", f"feast_rl_ros.nodes.{name}", "--ros-args",
                             *args], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
                            start_new_session=True, preexec_fn=die_with_parent)


@pytest.mark.parametrize("wildcard_first", [True, False])
def test_p_beats_every_section_whatever_their_order(ros, tmp_path, wildcard_first):
    wild = "/**:\n  ros__parameters:\n    seed: 5\n    eta: 0.005\n"
    own = "/**/clustering:\n  ros__parameters:\n    seed: 1\n    eta: 0.001\n    theta_open: 0.02\n"
    f = tmp_path / "p.yaml"
    f.write_text(wild + own if wildcard_first else own + wild)
    p = start(ros, tmp_path, ["--params-file", str(f), "-p", "seed:=3", "-p", "eta:=2e-3"])
    try:
        seed, eta, theta_open = get_params(ros, "/clustering", ["seed", "eta", "theta_open"])
        assert seed.integer_value == 3 and eta.double_value == 2e-3  # -p wins
        assert theta_open.double_value == 0.02  # the node's own section beats /**
    finally:
        stop([p])
    # feast-rl reads the same file with the same rules: --set plays the part of -p
    pre = load_preset(f, set_overrides(["clustering.seed=3", "clustering.eta=2e-3"]))
    assert (pre.clustering.seed, pre.clustering.eta, pre.clustering.theta_open) == (3, 2e-3, 0.02)


def test_a_preset_applies_in_a_namespace(ros, tmp_path):
    preset = ROOT / "config" / "cart_pole.yaml"
    p = start(ros, tmp_path, ["-r", "__ns:=/agent1", "--params-file", str(preset)])
    try:
        low, eta_td = get_params(ros, "/agent1/clustering", ["obs_low", "eta_td"])
        want = load_preset("cart_pole").clustering
        assert list(low.double_array_value) == want.obs_low and eta_td.double_value == want.eta_td
    finally:
        stop([p])


def test_integer_lists_for_decimal_parameters_are_read_alike(ros, tmp_path):
    f = tmp_path / "ints.yaml"
    f.write_text("/**/clustering:\n  ros__parameters:\n    obs_low: [-2, -1, 0, -1]\n"
                 "    obs_high: [2, 1, 1, 1]\n")
    p = start(ros, tmp_path, ["--params-file", str(f)])
    try:
        (low,) = get_params(ros, "/clustering", ["obs_low"])
        assert list(low.double_array_value) == [-2.0, -1.0, 0.0, -1.0]
    finally:
        stop([p])
    assert load_preset(f).clustering.obs_low == [-2.0, -1.0, 0.0, -1.0]


def test_a_shared_checkpoint_path_is_refused(ros, tmp_path):
    f = tmp_path / "shared.yaml"
    f.write_text("/**:\n  ros__parameters:\n    checkpoint_path: one.npz\n")
    p = subprocess.run([sys.executable, "-m", "feast_rl_ros.nodes.clustering", "--ros-args",
                        "--params-file", str(f)], env=ros_env(tmp_path, ros.ctx.get_domain_id()),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "would make every node write the same file" in p.stderr, p.stderr
