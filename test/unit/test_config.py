import dataclasses

import pytest

from feast_rl_ros.config import PresetError, load_preset, preset_names, to_yaml
from feast_rl_ros.core.clustering import ClusteringConfig

PAPER = {  # Table 3: (eta, eta decay, theta_open, eta_td, layers, gamma, actor, critic, tau_a, tau_c)
    "mountain_car": (1e-5, 0.1, 1e-2, 1e-3, [100], 0.99, 0.1, 0.1, 5, 5),
    "cart_pole": (1e-3, 1e-3, 1e-3, 1e-1, [100], 0.95, 0.1, 0.1, 50, 10),
    "acrobot": (1e-3, 0.1, 1e-2, 1e-2, [20, 20], 0.95, 0.1, 1e-2, 10, 10),
    "acrobot_single_layer": (1e-3, 1e-2, 1e-1, 1e-2, [100], 0.99, 0.1, 0.1, 10, 10),
}


@pytest.mark.parametrize("name", sorted(PAPER))
def test_presets_carry_table_3(name):
    p = load_preset(name)
    c, a = p.clustering, p.actor_critic
    want = PAPER[name]
    assert c.n_neurons == want[4]
    got = (c.eta, c.eta_decay_factor, c.theta_open, c.eta_td, a.gamma, a.actor_lr, a.critic_lr,
           a.tau_a, a.tau_c)
    assert got == pytest.approx(want[:4] + want[5:])
    assert a.epsilon_min == 0.01 and a.epsilon_decay_episodes == 500


def test_acrobot_first_layer_is_per_dimension():
    assert load_preset("acrobot").clustering.per_dimension


def test_all_presets_listed():
    assert set(PAPER) <= set(preset_names())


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
