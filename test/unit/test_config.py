import dataclasses

import pytest

from feast_rl_ros.config import PresetError, load_preset, preset_names, to_yaml
from feast_rl_ros.core.clustering import ClusteringConfig
from feast_rl_ros.experiments.paper import TABLE_3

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


def test_wrong_type_and_range(tmp_path):
    with pytest.raises(PresetError, match="'eta' must be a number"):
        load_preset(write(tmp_path, "clustering:\n  ros__parameters:\n    eta: fast\n"))
    with pytest.raises(PresetError, match="'gamma' must be <= 1"):
        load_preset(write(tmp_path, "actor_critic:\n  ros__parameters:\n    gamma: 1.5\n"))
    with pytest.raises(PresetError, match="'trace_on' must be one of"):
        load_preset(write(tmp_path, "clustering:\n  ros__parameters:\n    trace_on: all\n"))
    with pytest.raises(PresetError, match="unknown node section"):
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
