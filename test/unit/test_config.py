import dataclasses
import re
from pathlib import Path

import pytest

from feast_rl_ros.config import PresetError, load_preset, preset_names, to_yaml
from feast_rl_ros.core.clustering import ClusteringConfig
from feast_rl_ros.experiments.paper import TABLE_3

ROOT = Path(__file__).resolve().parents[2]

TABLE_3_PRESETS = {"mountain_car": "mountain_car", "cart_pole": "cart_pole",
                   "acrobot_table3": "acrobot", "acrobot_single_layer": "acrobot_single_layer"}
TUNED = {  # config/acrobot.yaml departs from Table 3 (c) in these keys only (see its comments)
    "acrobot": {"eta", "eta_td", "gamma", "actor_lr", "critic_lr", "tau_a", "tau_c",
                "epsilon_decay_episodes"},
}


def table_3_values(preset):
    p = load_preset(preset)
    values = {**dataclasses.asdict(p.clustering), **dataclasses.asdict(p.actor_critic)}
    return values


@pytest.mark.parametrize("preset, column", sorted(TABLE_3_PRESETS.items()))
def test_presets_carry_table_3(preset, column):
    got = table_3_values(preset)
    for key, want in TABLE_3[column].items():
        assert got[key] == pytest.approx(want), key


def test_tuned_acrobot_departs_only_where_documented():
    got = table_3_values("acrobot")
    differ = {k for k, v in TABLE_3["acrobot"].items() if got[k] != pytest.approx(v)}
    assert differ == TUNED["acrobot"]
    assert got["eta_td"] > 0  # TD modulation stays on


def test_acrobot_first_layer_is_per_dimension():
    assert load_preset("acrobot").clustering.per_dimension
    assert load_preset("acrobot_table3").clustering.per_dimension


def test_all_presets_listed():
    assert set(TABLE_3_PRESETS) | {"acrobot", "tac_cart_pole", "ppo_acrobot"} <= set(preset_names())


def write(tmp_path, body):
    f = tmp_path / "p.yaml"
    f.write_text(body)
    return f


def test_unknown_key_names_key_and_file(tmp_path):
    f = write(tmp_path, "clustering:\n  ros__parameters:\n    etaa: 0.1\n")
    with pytest.raises(PresetError, match=r"p\.yaml.*etaa"):
        load_preset(f)


def test_an_old_name_is_refused_with_its_new_one(tmp_path):
    f = write(tmp_path, "/**/clustering:\n  ros__parameters:\n    learn: false\n")
    with pytest.raises(PresetError, match=r"\['learn'\] \('learn' is now 'plasticity'\)"):
        load_preset(f)
    with pytest.raises(PresetError, match="'learn' is now 'plasticity'"):
        load_preset("cart_pole", overrides={"clustering": {"learn": False}})


def test_wrong_type_and_range(tmp_path):
    with pytest.raises(PresetError, match="'eta' must be a number"):
        load_preset(write(tmp_path, "clustering:\n  ros__parameters:\n    eta: fast\n"))
    with pytest.raises(PresetError, match="'gamma' must be <= 1"):
        load_preset(write(tmp_path, "actor_critic:\n  ros__parameters:\n    gamma: 1.5\n"))
    with pytest.raises(PresetError, match="'trace_on' must be one of"):
        load_preset(write(tmp_path, "clustering:\n  ros__parameters:\n    trace_on: all\n"))
    with pytest.raises(PresetError, match="applies to none of the nodes"):
        load_preset(write(tmp_path, "clusterin:\n  ros__parameters:\n    eta: 0.1\n"))


def test_yaml_round_trip(tmp_path):
    p = load_preset("acrobot")
    f = write(tmp_path, to_yaml(p))
    q = load_preset(f)
    assert dataclasses.asdict(q.clustering) == dataclasses.asdict(p.clustering)
    assert q.actor_critic == p.actor_critic and q.env == p.env


def test_every_param_has_a_description():
    for f in dataclasses.fields(ClusteringConfig):
        assert f.metadata["param"].doc


def test_one_reader_for_files_and_options(tmp_path):
    from feast_rl_ros.config import set_overrides

    p = load_preset("cart_pole", set_overrides(["clustering.eta=1e-3", "actor_critic.gamma=0.9"]))
    assert p.clustering.eta == 1e-3 and p.actor_critic.gamma == 0.9  # 1e-3 is a number, as in ROS
    with pytest.raises(PresetError, match=r"--set clustering.eta=fast: 'eta' must be a number"):
        load_preset("cart_pole", set_overrides(["clustering.eta=fast"]))
    with pytest.raises(PresetError, match=r"--set clustering\.obs_low=\[1, 2\.0: not valid YAML"):
        set_overrides(["clustering.obs_low=[1, 2.0"])
    with pytest.raises(PresetError, match=r"expected SECTION\.KEY=VALUE"):
        set_overrides(["eta=0.1"])
    f = write(tmp_path, "/**/clustering:\n  ros__parameters:\n    obs_low: [-2.4, -1, 0.0]\n")
    with pytest.raises(PresetError, match="mixes integers and decimals"):
        load_preset(f)


def test_sections_under_namespaces(tmp_path):
    f = write(tmp_path, "/agent1/clustering:\n  ros__parameters:\n    eta: 0.002\n")
    assert load_preset(f, namespace="/agent1").clustering.eta == 0.002
    with pytest.raises(PresetError, match="applies to none of the nodes"):
        load_preset(f)  # no namespace: the section is for another node
    f = write(tmp_path, "/**/clustering:\n  ros__parameters:\n    eta: 0.003\n"
                        "/**:\n  ros__parameters:\n    eta: 0.004\n")
    assert load_preset(f).clustering.eta == 0.003  # the node's own section beats /**, any order


@pytest.mark.parametrize("body, match", [
    ("a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
     "c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\n", "aliases"),  # an alias bomb: refused at once
    ("x:\n" + "".join("  " * (i + 1) + f"k{i}:\n" for i in range(40)), "nested deeper"),
    ("clustering:\n  ros__parameters:\n    env_id: '" + "x" * 1_100_000 + "'\n", "at most"),
])
def test_hostile_files_are_refused_quickly(tmp_path, body, match):
    import time

    f = write(tmp_path, body)
    t0 = time.monotonic()
    with pytest.raises(PresetError, match=match) as err:
        load_preset(f)
    assert time.monotonic() - t0 < 2.0 and len(str(err.value)) < 400


def test_error_messages_cut_long_values(tmp_path):
    f = write(tmp_path, "/**/clustering:\n  ros__parameters:\n    trace_on: '" + "y" * 5000 + "'\n")
    with pytest.raises(PresetError, match="trace_on") as err:
        load_preset(f)
    assert len(str(err.value)) < 400


def test_show_names_every_observation_dimension_beside_its_bounds():
    import contextlib
    import io

    from feast_rl_ros.cli import main

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["show", "robot_example"]) == 0
    text = buf.getvalue()
    assert "x[2] /joint_states:pole_hinge.position in [-0.2095, 0.2095]" in text
    assert "# actions per group: [2] (geometry_msgs/msg/Twist on /cmd_vel)" in text  # the table
    assert "#   action 0: linear.x = 1" in text and "#   action 1: linear.x = -1" in text
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["show", "cart_pole"]) == 0
    assert "x[3] pole.angular_velocity in [-0.75, 0.75]" in buf.getvalue()
    assert "/**/clustering:" in buf.getvalue()  # valid under any namespace


def test_train_refuses_a_robot_preset(capsys):
    from feast_rl_ros.cli import main

    assert main(["train", "--preset", "robot_example", "--out", "/tmp/never"]) == 2
    assert "wires a robot (source: topics)" in capsys.readouterr().err


@pytest.mark.parametrize("table, n_actions, fragment", [
    ([[1.0], [-1.0], [0.0]], [2], "action_adapter gives actions [3] (the table's rows), but"
                                  " n_actions is [2]"),
    ([[1.0]], [], "action_adapter gives actions [1] (the table's rows): a group of one action"
                  " leaves the learner no choice"),
    ([[1.0]], [1], "'n_actions' must be >= 2, got 1"),
])
def test_an_action_table_is_checked_against_the_action_count(tmp_path, capsys, table, n_actions,
                                                             fragment):
    """A table whose rows differ from n_actions (3 rows gave 3 actions, 1 row 1 action, silently)
    is refused by the settings (the node at start-up) and by `feast-rl show`, naming both."""
    import yaml

    from feast_rl_ros.cli import main

    doc = yaml.safe_load((ROOT / "config" / "robot_example.yaml").read_text())
    bridge = doc["/**/env_bridge"]["ros__parameters"]
    bridge["action_adapter"] = yaml.safe_dump({"adapter": "twist_table", "fields": ["linear.x"],
                                               "table": table}, default_flow_style=True).strip()
    bridge["n_actions"] = n_actions
    f = tmp_path / "robot.yaml"
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(PresetError, match=re.escape(fragment)):
        load_preset(str(f))
    assert main(["show", str(f)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1, err
